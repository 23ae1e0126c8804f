//! A synthetic star catalog and a star-tracker model that sees it: star vectors, not tidy
//! attitudes, for QUEST (`crate::sensors::quest`).
//!
//! - **Catalog.** `count` stars placed uniformly on the celestial sphere, with visual
//!   magnitudes uniform in `[brightest, faintest]`, all drawn from one ChaCha20 stream of the
//!   seed, so a seed is a catalog. A real sky has many more faint stars than bright ones; the
//!   uniform law keeps the density and the noise levels easy to state and to test.
//! - **Tracker.** A boresight and a field of view (half-angle), fixed in the body frame; it
//!   reports the `max_stars` brightest catalog stars inside the field down to
//!   `magnitude_limit`. Each measured direction is the true body direction turned by a small
//!   random rotation of 1-sigma `σ(m) = centroid_sigma · 10^(0.2 (m − reference_magnitude))`
//!   about each axis perpendicular to it: photon noise, fainter stars centroid worse.

use nalgebra::Vector3;
use rand::RngExt;
use rand::SeedableRng;
use rand_chacha::ChaCha20Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::attitude::{Quat, attitude_matrix};
use crate::sensors::quest::StarObservation;

/// One catalog star.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CatalogStar {
    /// Unit direction, inertial (J2000).
    pub direction: Vector3<f64>,
    /// Visual magnitude.
    pub magnitude: f64,
}

/// A synthetic star catalog.
#[derive(Debug, Clone, PartialEq)]
pub struct StarCatalog {
    /// The stars, in the order drawn.
    pub stars: Vec<CatalogStar>,
    /// Indices of `stars` by increasing inertial z (sine of the declination): a field's stars
    /// lie in one band of it, so a frame looks at a few percent of the sky, not all of it.
    by_z: Vec<usize>,
}

impl StarCatalog {
    /// `count` stars from `seed`, magnitudes uniform in `[brightest, faintest]`.
    pub fn generate(seed: u64, count: usize, brightest: f64, faintest: f64) -> StarCatalog {
        let mut rng = ChaCha20Rng::seed_from_u64(seed);
        let stars = (0..count)
            .map(|_| CatalogStar {
                direction: random_unit(&mut rng),
                magnitude: brightest + (faintest - brightest) * rng.random::<f64>(),
            })
            .collect();
        StarCatalog::new(stars)
    }

    /// A catalog of these stars.
    pub fn new(stars: Vec<CatalogStar>) -> StarCatalog {
        let mut by_z: Vec<usize> = (0..stars.len()).collect();
        by_z.sort_by(|&a, &b| stars[a].direction.z.total_cmp(&stars[b].direction.z));
        StarCatalog { stars, by_z }
    }

    /// The stars whose declination is within `radius` of that of the unit `centre` (a superset
    /// of those within `radius` of it: a declination difference never exceeds the angle).
    fn band(&self, centre: &Vector3<f64>, radius: f64) -> impl Iterator<Item = &CatalogStar> {
        use std::f64::consts::FRAC_PI_2;
        let dec = centre.z.clamp(-1.0, 1.0).asin();
        let lo = (dec - radius).max(-FRAC_PI_2).sin();
        let hi = (dec + radius).min(FRAC_PI_2).sin();
        let z = |&i: &usize| self.stars[i].direction.z;
        let start = self.by_z.partition_point(|i| z(i) < lo);
        let end = self.by_z.partition_point(|i| z(i) <= hi);
        self.by_z[start..end.max(start)]
            .iter()
            .map(|&i| &self.stars[i])
    }
}

fn random_unit(rng: &mut ChaCha20Rng) -> Vector3<f64> {
    loop {
        let v = Vector3::new(
            StandardNormal.sample(rng),
            StandardNormal.sample(rng),
            StandardNormal.sample(rng),
        );
        let n: f64 = v.norm();
        if n > 1e-6 {
            return v / n;
        }
    }
}

/// A star tracker fixed to the body.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StarTracker {
    /// Boresight, unit vector in the body frame.
    pub boresight: Vector3<f64>,
    /// Half-angle of the (circular) field of view, rad.
    pub fov_half_angle_rad: f64,
    /// Stars reported per frame at most (the brightest).
    pub max_stars: usize,
    /// Stars fainter than this are not detected.
    pub magnitude_limit: f64,
    /// Centroid 1-sigma of a star of `reference_magnitude`, rad.
    pub centroid_sigma_rad: f64,
    /// The magnitude `centroid_sigma_rad` is given for.
    pub reference_magnitude: f64,
}

impl StarTracker {
    /// The 1-sigma of a star of magnitude `m`, rad.
    pub fn sigma(&self, magnitude: f64) -> f64 {
        self.centroid_sigma_rad * 10f64.powf(0.2 * (magnitude - self.reference_magnitude))
    }

    /// One frame at true attitude `attitude` (inertial → body): the matched stars, brightest
    /// first, each with its measured body vector, catalog vector and sigma.
    pub fn observe(
        &self,
        catalog: &StarCatalog,
        attitude: &Quat,
        rng: &mut ChaCha20Rng,
    ) -> Vec<StarObservation> {
        let a = attitude_matrix(attitude);
        let cos_fov = self.fov_half_angle_rad.cos();
        // The band is searched with a hair of margin: a star on the field's edge is then
        // decided by the same cone test as without the index.
        let boresight = a.transpose() * self.boresight;
        let mut seen: Vec<(&CatalogStar, Vector3<f64>)> = catalog
            .band(&boresight, self.fov_half_angle_rad + 1e-9)
            .filter(|s| s.magnitude <= self.magnitude_limit)
            .map(|s| (s, a * s.direction))
            .filter(|(_, b)| b.dot(&self.boresight) >= cos_fov)
            .collect();
        seen.sort_by(|x, y| x.0.magnitude.total_cmp(&y.0.magnitude));
        seen.truncate(self.max_stars);
        seen.into_iter()
            .map(|(s, b)| {
                let sigma = self.sigma(s.magnitude);
                StarObservation {
                    body: perturb(rng, &b, sigma),
                    reference: s.direction,
                    sigma_rad: sigma,
                }
            })
            .collect()
    }
}

/// `b` turned by a small random rotation of 1-sigma `sigma` about each axis perpendicular to it.
fn perturb(rng: &mut ChaCha20Rng, b: &Vector3<f64>, sigma: f64) -> Vector3<f64> {
    let helper = if b.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let e1 = b.cross(&helper).normalize();
    let e2 = b.cross(&e1);
    let n1: f64 = StandardNormal.sample(rng);
    let n2: f64 = StandardNormal.sample(rng);
    (b + (e1 * n1 + e2 * n2) * sigma).normalize()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::attitude::{attitude_error, rotq};
    use crate::sensors::quest::{QuestError, quest};

    fn tracker() -> StarTracker {
        StarTracker {
            boresight: Vector3::z(),
            fov_half_angle_rad: 4f64.to_radians(),
            max_stars: 8,
            magnitude_limit: 6.0,
            centroid_sigma_rad: 5e-6,
            reference_magnitude: 4.0,
        }
    }

    fn random_attitude(rng: &mut ChaCha20Rng) -> Quat {
        rotq(&(random_unit(rng) * rng.random_range(0.0..std::f64::consts::PI)))
    }

    #[test]
    fn a_seed_is_a_catalog() {
        let a = StarCatalog::generate(7, 1000, 1.0, 7.0);
        assert_eq!(a, StarCatalog::generate(7, 1000, 1.0, 7.0));
        assert_ne!(a, StarCatalog::generate(8, 1000, 1.0, 7.0));
        assert!(
            a.stars
                .iter()
                .all(|s| (s.direction.norm() - 1.0).abs() < 1e-12)
        );
        assert!(a.stars.iter().all(|s| (1.0..=7.0).contains(&s.magnitude)));
    }

    #[test]
    fn a_field_holds_the_stars_the_density_predicts() {
        // 20 000 stars, 5/6 of them brighter than the limit 6 (uniform in 1–7): a 4° field
        // (solid-angle fraction (1 − cos 4°)/2 = 1.22e-3) holds 20.3 on average. Over 400
        // pointings the mean has a standard error of √(20.3/400) ≈ 0.23: within 1.5 of it.
        let catalog = StarCatalog::generate(11, 20_000, 1.0, 7.0);
        let mut t = tracker();
        t.max_stars = usize::MAX;
        let mut rng = ChaCha20Rng::seed_from_u64(12);
        let frames = 400;
        let mut total = 0;
        for _ in 0..frames {
            let q = random_attitude(&mut rng);
            let obs = t.observe(&catalog, &q, &mut rng);
            let a = attitude_matrix(&q);
            for o in &obs {
                assert!((a * o.reference).angle(&t.boresight) <= t.fov_half_angle_rad + 1e-12);
            }
            total += obs.len();
        }
        let want = 20_000.0 * 5.0 / 6.0 * (1.0 - t.fov_half_angle_rad.cos()) / 2.0;
        let mean = total as f64 / frames as f64;
        assert!((mean - want).abs() < 1.5, "{mean} vs {want}");
    }

    #[test]
    fn the_declination_index_finds_what_a_full_scan_finds() {
        // Any pointing, the poles included: the stars a frame reports are the brightest of a
        // scan of the whole catalog, in the same order.
        let catalog = StarCatalog::generate(17, 20_000, 1.0, 7.0);
        let mut t = tracker();
        let mut rng = ChaCha20Rng::seed_from_u64(18);
        let mut poles = vec![
            rotq(&Vector3::zeros()),
            rotq(&(Vector3::x() * std::f64::consts::PI)),
        ];
        poles.extend((0..300).map(|_| random_attitude(&mut rng)));
        for (k, q) in poles.iter().enumerate() {
            t.boresight = if k % 2 == 0 {
                Vector3::z()
            } else {
                Vector3::new(0.6, 0.0, 0.8)
            };
            let a = attitude_matrix(q);
            let mut all: Vec<&CatalogStar> = catalog
                .stars
                .iter()
                .filter(|s| s.magnitude <= t.magnitude_limit)
                .filter(|s| (a * s.direction).dot(&t.boresight) >= t.fov_half_angle_rad.cos())
                .collect();
            all.sort_by(|x, y| x.magnitude.total_cmp(&y.magnitude));
            all.truncate(t.max_stars);
            let seen = t.observe(&catalog, q, &mut rng);
            let want: Vec<Vector3<f64>> = all.iter().map(|s| s.direction).collect();
            let got: Vec<Vector3<f64>> = seen.iter().map(|o| o.reference).collect();
            assert_eq!(got, want, "pointing {k}");
        }
    }

    #[test]
    fn frames_through_quest_are_consistent_with_their_covariance() {
        // The tracker's per-star sigmas are QUEST's: the NEES of its attitudes averages 3
        // (±0.3: the standard error over 1000 frames is 0.08).
        let catalog = StarCatalog::generate(13, 20_000, 1.0, 7.0);
        let t = tracker();
        let mut rng = ChaCha20Rng::seed_from_u64(14);
        let (mut sum, mut n, mut too_few) = (0.0, 0, 0);
        for _ in 0..1000 {
            let q = random_attitude(&mut rng);
            let obs = t.observe(&catalog, &q, &mut rng);
            assert!(obs.len() <= t.max_stars);
            // Brightest first.
            assert!(obs.windows(2).all(|w| w[0].sigma_rad <= w[1].sigma_rad));
            match quest(&obs) {
                Ok(s) => {
                    let e = attitude_error(&s.attitude, &q);
                    let info = s.covariance.try_inverse().unwrap();
                    sum += (e.transpose() * info * e)[(0, 0)];
                    n += 1;
                }
                Err(QuestError::TooFewStars { usable }) => {
                    assert!(usable < 2);
                    too_few += 1;
                }
                Err(e) => panic!("{e}"),
            }
        }
        assert!(n > 950, "{n} solved, {too_few} with too few stars");
        let mean = sum / n as f64;
        assert!((mean - 3.0).abs() < 0.3, "mean NEES {mean}");
    }

    #[test]
    fn a_sparse_sky_gives_frames_with_too_few_stars() {
        // 100 stars over the whole sky: a 4° field holds 0.12 on average, so most frames are
        // invalid (too few stars), never a made-up attitude.
        let catalog = StarCatalog::generate(15, 100, 1.0, 5.0);
        let t = tracker();
        let mut rng = ChaCha20Rng::seed_from_u64(16);
        let mut invalid = 0;
        for _ in 0..200 {
            let q = random_attitude(&mut rng);
            if matches!(
                quest(&t.observe(&catalog, &q, &mut rng)),
                Err(QuestError::TooFewStars { .. })
            ) {
                invalid += 1;
            }
        }
        assert!(invalid > 190, "{invalid}");
    }
}
