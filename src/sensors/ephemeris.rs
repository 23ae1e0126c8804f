//! Low-precision Sun and Moon ephemerides and the star tracker's exclusion geometry.
//!
//! The star tracker is blind when the Sun or the Moon is within its exclusion angle of the
//! boresight. With these positions the starless intervals follow from the geometry (the orbit's
//! beta angle, the tracker's mounting) instead of being listed by hand.
//!
//! The series are those of the Astronomical Almanac's low-precision formulae, as given by
//! Vallado, *Fundamentals of Astrodynamics and Applications*, algorithms 29 and 31:
//! - Sun: mean longitude, mean anomaly and the equation of centre, ~0.01° over 1950–2050;
//! - Moon: six longitude, four latitude and four parallax terms, ~0.3° and ~1 % in distance.
//!
//! Both are about the mean equator and equinox of date, which drifts from J2000 by precession,
//! 0.014° per year: far inside exclusion angles of tens of degrees. Times are TT
//! (TAI + 32.184 s).

use nalgebra::Vector3;
use padstream_messages::StarStatus;

use crate::time::calendar::TaiNs;

/// Julian date of 1970-01-01T00:00:00 (the `TaiNs` origin).
const JD_1970: f64 = 2_440_587.5;
/// The J2000 epoch, Julian date (TT).
const JD_J2000: f64 = 2_451_545.0;
/// TT − TAI, s.
const TT_MINUS_TAI_S: f64 = 32.184;
/// The astronomical unit, km.
pub const AU_KM: f64 = 149_597_870.7;
/// Earth's equatorial radius, km (WGS-84).
pub const EARTH_RADIUS_KM: f64 = 6378.137;

/// Julian centuries of TT since J2000 at the TAI instant `t`.
pub fn centuries_tt(t: TaiNs) -> f64 {
    let days = (t.0 as f64 * 1e-9 + TT_MINUS_TAI_S) / 86_400.0;
    (JD_1970 + days - JD_J2000) / 36_525.0
}

fn sin_d(deg: f64) -> f64 {
    deg.to_radians().sin()
}

fn cos_d(deg: f64) -> f64 {
    deg.to_radians().cos()
}

/// Mean obliquity of the ecliptic, degrees.
fn obliquity_deg(t: f64) -> f64 {
    23.439_291 - 0.013_004_2 * t
}

/// Geocentric position of the Sun, km, mean equator and equinox of date.
pub fn sun_position_km(at: TaiNs) -> Vector3<f64> {
    let t = centuries_tt(at);
    let mean_longitude = 280.460 + 36_000.771 * t;
    let m = 357.529_109_2 + 35_999.050_34 * t;
    let longitude = mean_longitude + 1.914_666_471 * sin_d(m) + 0.019_994_643 * sin_d(2.0 * m);
    let r_au = 1.000_140_612 - 0.016_708_617 * cos_d(m) - 0.000_139_589 * cos_d(2.0 * m);
    let eps = obliquity_deg(t);
    Vector3::new(
        cos_d(longitude),
        cos_d(eps) * sin_d(longitude),
        sin_d(eps) * sin_d(longitude),
    ) * (r_au * AU_KM)
}

/// Geocentric position of the Moon, km, mean equator and equinox of date.
pub fn moon_position_km(at: TaiNs) -> Vector3<f64> {
    let t = centuries_tt(at);
    let longitude = 218.32 + 481_267.881_3 * t + 6.29 * sin_d(134.9 + 477_198.85 * t)
        - 1.27 * sin_d(259.2 - 413_335.38 * t)
        + 0.66 * sin_d(235.7 + 890_534.23 * t)
        + 0.21 * sin_d(269.9 + 954_397.70 * t)
        - 0.19 * sin_d(357.5 + 35_999.05 * t)
        - 0.11 * sin_d(186.6 + 966_404.05 * t);
    let latitude = 5.13 * sin_d(93.3 + 483_202.03 * t) + 0.28 * sin_d(228.2 + 960_400.87 * t)
        - 0.28 * sin_d(318.3 + 6_003.18 * t)
        - 0.17 * sin_d(217.6 - 407_332.20 * t);
    let parallax = 0.9508
        + 0.0518 * cos_d(134.9 + 477_198.85 * t)
        + 0.0095 * cos_d(259.2 - 413_335.38 * t)
        + 0.0078 * cos_d(235.7 + 890_534.23 * t)
        + 0.0028 * cos_d(269.9 + 954_397.70 * t);
    let r = EARTH_RADIUS_KM / sin_d(parallax);
    let eps = obliquity_deg(t);
    let (sl, cl) = (sin_d(longitude), cos_d(longitude));
    let (sb, cb) = (sin_d(latitude), cos_d(latitude));
    Vector3::new(
        cb * cl,
        cos_d(eps) * cb * sl - sin_d(eps) * sb,
        sin_d(eps) * cb * sl + cos_d(eps) * sb,
    ) * r
}

/// The exclusion half-angles of a star tracker, rad.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Exclusion {
    /// The Sun within this of the boresight blinds the tracker.
    pub sun_rad: f64,
    /// The Moon within this of the boresight blinds the tracker.
    pub moon_rad: f64,
}

/// Whether the body at geocentric `target` (km) is hidden from `observer` (km) by the Earth.
fn behind_earth(observer: &Vector3<f64>, target: &Vector3<f64>) -> bool {
    let d = target - observer;
    let s = -observer.dot(&d) / d.norm_squared();
    // The closest point of the line of sight to the Earth's centre, if between the two.
    (0.0..1.0).contains(&s) && (observer + d * s).norm() < EARTH_RADIUS_KM
}

/// The cause that blinds a tracker with inertial unit `boresight` on a spacecraft at geocentric
/// `position` (km) at `at`, if any: the Sun first, then the Moon, each only when within its
/// exclusion angle and not behind the Earth.
pub fn blinding(
    boresight: &Vector3<f64>,
    position: &Vector3<f64>,
    at: TaiNs,
    exclusion: &Exclusion,
) -> Option<StarStatus> {
    let seen = |body: Vector3<f64>, limit: f64| {
        let d = body - position;
        !behind_earth(position, &body) && boresight.angle(&d) < limit
    };
    if seen(sun_position_km(at), exclusion.sun_rad) {
        Some(StarStatus::Sun)
    } else if seen(moon_position_km(at), exclusion.moon_rad) {
        Some(StarStatus::Moon)
    } else {
        None
    }
}

/// The beta angle of an orbit: the Sun's elevation above the orbit plane, rad (`normal` the
/// orbit's unit angular-momentum vector, inertial).
pub fn beta_angle(normal: &Vector3<f64>, at: TaiNs) -> f64 {
    let sun = sun_position_km(at).normalize();
    std::f64::consts::FRAC_PI_2 - normal.angle(&sun)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::time::calendar::{TimeSystem, parse_iso};

    fn at(text: &str) -> TaiNs {
        parse_iso(text, TimeSystem::Utc).unwrap()
    }

    fn declination_deg(v: &Vector3<f64>) -> f64 {
        (v.z / v.norm()).asin().to_degrees()
    }

    #[test]
    fn the_sun_keeps_the_seasons() {
        // Solstices and equinoxes of 2003 (USNO: Mar 21 01:00, Jun 21 19:10, Sep 23 10:47,
        // Dec 22 07:04 UTC). Declination ±(obliquity) at the solstices, 0 at the equinoxes,
        // to the series' 0.01° plus the minutes the times are rounded to (≤ 0.01°).
        let eps = obliquity_deg(0.03);
        let cases = [
            ("2003-03-21T01:00:00Z", 0.0),
            ("2003-06-21T19:10:00Z", eps),
            ("2003-09-23T10:47:00Z", 0.0),
            ("2003-12-22T07:04:00Z", -eps),
        ];
        for (t, want) in cases {
            let dec = declination_deg(&sun_position_km(at(t)));
            assert!((dec - want).abs() < 0.03, "{t}: {dec}");
        }
        // Perihelion early January (0.98329 AU), aphelion early July (1.01671 AU).
        let r = |t| sun_position_km(at(t)).norm() / AU_KM;
        assert!((r("2003-01-04T05:00:00Z") - 0.98329).abs() < 2e-4);
        assert!((r("2003-07-04T06:00:00Z") - 1.01671).abs() < 2e-4);
    }

    #[test]
    fn the_moon_stays_on_its_orbit() {
        // Over two months: distance within the perigee–apogee range, ecliptic latitude within
        // the 5.15° inclination (+ the series' 0.3°), and back to its direction after one
        // sidereal month (27.32 d) to within the series' error and the orbit's perturbations.
        let start = at("2003-10-01T00:00:00Z");
        let eps = obliquity_deg(0.04).to_radians();
        let step = 6 * 3600 * 1_000_000_000_i64;
        for k in 0..240 {
            let t = TaiNs(start.0 + k * step);
            let m = moon_position_km(t);
            assert!((350_000.0..410_000.0).contains(&m.norm()), "{}", m.norm());
            // The ecliptic pole in equatorial coordinates.
            let pole = Vector3::new(0.0, -eps.sin(), eps.cos());
            let lat = (m.normalize().dot(&pole)).asin().to_degrees();
            assert!(lat.abs() < 5.5, "{lat}");
        }
        let month = (27.321_66 * 86_400.0 * 1e9) as i64;
        let a = moon_position_km(start);
        let b = moon_position_km(TaiNs(start.0 + month));
        assert!(
            a.angle(&b).to_degrees() < 8.0,
            "{}",
            a.angle(&b).to_degrees()
        );
    }

    #[test]
    fn blinding_follows_the_geometry() {
        let t = at("2003-10-01T00:00:00Z");
        let exclusion = Exclusion {
            sun_rad: 45f64.to_radians(),
            moon_rad: 20f64.to_radians(),
        };
        let sun = sun_position_km(t).normalize();
        let moon = moon_position_km(t);
        // A spacecraft on the day side, 600 km up, toward the Sun.
        let day = sun * (EARTH_RADIUS_KM + 600.0);
        assert_eq!(blinding(&sun, &day, t, &exclusion), Some(StarStatus::Sun));
        let tilted = (sun + sun.cross(&Vector3::z()).normalize() * 0.7).normalize();
        assert_eq!(
            blinding(&tilted, &day, t, &exclusion),
            Some(StarStatus::Sun)
        );
        let away = sun.cross(&moon).normalize();
        assert_eq!(blinding(&away, &day, t, &exclusion), None);
        // Behind the Earth the Sun blinds nothing.
        let night = -sun * (EARTH_RADIUS_KM + 600.0);
        assert_eq!(blinding(&sun, &night, t, &exclusion), None);
        // Looking at the Moon from above the sub-lunar point. Five days after the new moon of
        // 2003-09-26 the Moon is ~60° from the Sun, outside the Sun's 45°.
        let from = moon.normalize() * (EARTH_RADIUS_KM + 600.0);
        let look = (moon - from).normalize();
        assert!(
            sun.angle(&look) > exclusion.sun_rad + 0.1,
            "{}",
            sun.angle(&look)
        );
        assert_eq!(
            blinding(&look, &from, t, &exclusion),
            Some(StarStatus::Moon)
        );
        // The same view with the Moon's exclusion narrowed below the pointing error: clear.
        let off = (look + look.cross(&Vector3::z()).normalize() * 0.1).normalize();
        let narrow = Exclusion {
            moon_rad: 0.05,
            ..exclusion
        };
        assert_eq!(blinding(&off, &from, t, &narrow), None);
    }

    #[test]
    fn beta_angle_of_an_orbit_in_the_ecliptic_is_zero() {
        let t = at("2003-10-01T00:00:00Z");
        let eps = obliquity_deg(0.04).to_radians();
        let ecliptic_pole = Vector3::new(0.0, -eps.sin(), eps.cos());
        assert!(beta_angle(&ecliptic_pole, t).abs() < 1e-3);
        let sun = sun_position_km(t).normalize();
        assert!((beta_angle(&sun, t) - std::f64::consts::FRAC_PI_2).abs() < 1e-9);
    }
}
