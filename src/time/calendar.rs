//! Calendar time stamps of telemetry files: ISO-8601 in TAI or UTC, or decimal seconds from a
//! declared epoch, converted exactly to integer nanoseconds on the TAI scale.
//!
//! Mission time is a TAI count (architecture.md): UTC stamps are moved onto it with the table of
//! leap seconds, so a file written in UTC across a leap second still gives evenly spaced
//! samples. Everything here is integer arithmetic; no stamp goes through an `f64`.

use std::fmt;

/// Nanoseconds per day.
const NS_PER_DAY: i64 = 86_400 * 1_000_000_000;
/// Nanoseconds per second.
const NS_PER_S: i64 = 1_000_000_000;

/// The time scale of a file's stamps and epoch.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TimeSystem {
    /// International Atomic Time: a uniform count, the scale of mission time.
    Tai,
    /// Coordinated Universal Time: TAI minus the leap seconds in force (37 s since 2017).
    Utc,
}

impl std::str::FromStr for TimeSystem {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.trim() {
            "TAI" => Ok(TimeSystem::Tai),
            "UTC" => Ok(TimeSystem::Utc),
            other => Err(format!("unknown time system `{other}` (TAI or UTC)")),
        }
    }
}

impl fmt::Display for TimeSystem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            TimeSystem::Tai => "TAI",
            TimeSystem::Utc => "UTC",
        })
    }
}

/// TAI − UTC from each UTC date on (IERS Bulletin C): `(days since 1970-01-01, seconds)`.
/// Dates before 1972 have no whole-second offset and are refused.
const LEAP_SECONDS: [(i64, i64); 28] = [
    (days_from_civil(1972, 1, 1), 10),
    (days_from_civil(1972, 7, 1), 11),
    (days_from_civil(1973, 1, 1), 12),
    (days_from_civil(1974, 1, 1), 13),
    (days_from_civil(1975, 1, 1), 14),
    (days_from_civil(1976, 1, 1), 15),
    (days_from_civil(1977, 1, 1), 16),
    (days_from_civil(1978, 1, 1), 17),
    (days_from_civil(1979, 1, 1), 18),
    (days_from_civil(1980, 1, 1), 19),
    (days_from_civil(1981, 7, 1), 20),
    (days_from_civil(1982, 7, 1), 21),
    (days_from_civil(1983, 7, 1), 22),
    (days_from_civil(1985, 7, 1), 23),
    (days_from_civil(1988, 1, 1), 24),
    (days_from_civil(1990, 1, 1), 25),
    (days_from_civil(1991, 1, 1), 26),
    (days_from_civil(1992, 7, 1), 27),
    (days_from_civil(1993, 7, 1), 28),
    (days_from_civil(1994, 7, 1), 29),
    (days_from_civil(1996, 1, 1), 30),
    (days_from_civil(1997, 7, 1), 31),
    (days_from_civil(1999, 1, 1), 32),
    (days_from_civil(2006, 1, 1), 33),
    (days_from_civil(2009, 1, 1), 34),
    (days_from_civil(2012, 7, 1), 35),
    (days_from_civil(2015, 7, 1), 36),
    (days_from_civil(2017, 1, 1), 37),
];

/// Days from 1970-01-01 to a proleptic Gregorian date (Hinnant's algorithm).
const fn days_from_civil(year: i64, month: i64, day: i64) -> i64 {
    let y = if month <= 2 { year - 1 } else { year };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let mp = (month + 9) % 12;
    let doy = (153 * mp + 2) / 5 + day - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

/// The date of a day count from 1970-01-01: `(year, month, day)`.
const fn civil_from_days(z: i64) -> (i64, i64, i64) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    (
        if month <= 2 {
            yoe + era * 400 + 1
        } else {
            yoe + era * 400
        },
        month,
        day,
    )
}

fn is_leap_year(y: i64) -> bool {
    (y % 4 == 0 && y % 100 != 0) || y % 400 == 0
}

fn days_in_month(y: i64, m: i64) -> i64 {
    match m {
        2 if is_leap_year(y) => 29,
        2 => 28,
        4 | 6 | 9 | 11 => 30,
        _ => 31,
    }
}

/// TAI − UTC in seconds on UTC day `day` (days since 1970), if the date is covered.
fn tai_minus_utc(day: i64) -> Option<i64> {
    LEAP_SECONDS
        .iter()
        .rev()
        .find(|(from, _)| *from <= day)
        .map(|&(_, s)| s)
}

/// Whether UTC day `day` ends with a leap second (23:59:60 exists).
fn ends_with_leap_second(day: i64) -> bool {
    match (tai_minus_utc(day), tai_minus_utc(day + 1)) {
        (Some(a), Some(b)) => b > a,
        _ => false,
    }
}

/// The first calendar year a stamp may have.
pub const FIRST_YEAR: i64 = 1900;
/// The last calendar year a stamp may have: 1900–2150 keeps every difference of two stamps,
/// and a stamp plus a day, inside the `i64` nanosecond count (±292 years).
pub const LAST_YEAR: i64 = 2150;

/// An instant on the TAI scale: nanoseconds since 1970-01-01T00:00:00 TAI.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct TaiNs(pub i64);

/// Why a time stamp could not be read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TimeError {
    /// Not of the form `YYYY-MM-DDTHH:MM:SS[.fffffffff][Z]`.
    #[error("`{0}` is not an ISO-8601 time stamp YYYY-MM-DDTHH:MM:SS[.fffffffff]")]
    Syntax(String),
    /// A field out of its range (month 13, 31 April, second 60 on a day without a leap second).
    #[error("`{0}` is not a valid date and time")]
    Range(String),
    /// More than nine decimals: finer than the nanosecond mission time counts.
    #[error("`{0}` has more than 9 decimals of a second")]
    Precision(String),
    /// A year outside [`FIRST_YEAR`, `LAST_YEAR`].
    #[error("`{0}` is outside the years {FIRST_YEAR}–{LAST_YEAR}")]
    Year(String),
    /// A UTC stamp before 1972, when UTC had no whole-second offset from TAI.
    #[error("`{0}` is before 1972-01-01 UTC, where no leap-second offset is defined")]
    BeforeLeapSeconds(String),
    /// A `Z` suffix on a TAI stamp (Z means UTC).
    #[error("`{0}` ends in `Z` (UTC) but the file's time system is TAI")]
    ZuluInTai(String),
    /// Seconds from the epoch that are not a decimal number.
    #[error("`{0}` is not a decimal number of seconds")]
    Seconds(String),
    /// Beyond ±292 years of nanoseconds.
    #[error("`{0}` is out of range")]
    Overflow(String),
}

/// Parses `digits` (ASCII digits only, at most 18) as an integer.
fn digits(text: &str) -> Option<i64> {
    if text.is_empty() || text.len() > 18 || !text.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    text.parse().ok()
}

/// Nanoseconds of a fraction of a second's digits (`"25"` → 250 000 000).
fn fraction_ns(frac: &str, whole: &str) -> Result<i64, TimeError> {
    if frac.len() > 9 {
        return Err(TimeError::Precision(whole.to_string()));
    }
    let v = digits(frac).ok_or_else(|| TimeError::Syntax(whole.to_string()))?;
    Ok(v * 10_i64.pow(9 - frac.len() as u32))
}

/// Reads `YYYY-MM-DDTHH:MM:SS[.f…][Z]` in `system` onto the TAI scale.
pub fn parse_iso(text: &str, system: TimeSystem) -> Result<TaiNs, TimeError> {
    let syntax = || TimeError::Syntax(text.to_string());
    let range = || TimeError::Range(text.to_string());
    let t = text.trim();
    let (t, zulu) = match t.strip_suffix('Z') {
        Some(rest) => (rest, true),
        None => (t, false),
    };
    if zulu && system == TimeSystem::Tai {
        return Err(TimeError::ZuluInTai(text.to_string()));
    }
    let (date, clock) = t.split_once('T').ok_or_else(syntax)?;
    let mut d = date.split('-');
    let (Some(y), Some(mo), Some(da), None) = (d.next(), d.next(), d.next(), d.next()) else {
        return Err(syntax());
    };
    if y.len() != 4 || mo.len() != 2 || da.len() != 2 {
        return Err(syntax());
    }
    let (hms, frac) = match clock.split_once('.') {
        Some((hms, frac)) => (hms, Some(frac)),
        None => (clock, None),
    };
    let mut c = hms.split(':');
    let (Some(h), Some(mi), Some(s), None) = (c.next(), c.next(), c.next(), c.next()) else {
        return Err(syntax());
    };
    if h.len() != 2 || mi.len() != 2 || s.len() != 2 {
        return Err(syntax());
    }
    let [year, month, day, hour, minute, second] =
        [y, mo, da, h, mi, s].map(|f| digits(f).unwrap_or(-1));
    if [year, month, day, hour, minute, second].contains(&-1) {
        return Err(syntax());
    }
    let nanos = match frac {
        Some(f) => fraction_ns(f, text)?,
        None => 0,
    };
    if !(FIRST_YEAR..=LAST_YEAR).contains(&year) {
        return Err(TimeError::Year(text.to_string()));
    }
    if !(1..=12).contains(&month)
        || day < 1
        || day > days_in_month(year, month)
        || hour > 23
        || minute > 59
        || second > 60
    {
        return Err(range());
    }
    let days = days_from_civil(year, month, day);
    let leap = second == 60;
    if leap && (hour != 23 || minute != 59) {
        return Err(range());
    }
    let of_day = (hour * 3600 + minute * 60 + second) * NS_PER_S + nanos;
    let ns = days * NS_PER_DAY + of_day;
    match system {
        TimeSystem::Tai => {
            if leap {
                return Err(range());
            }
            Ok(TaiNs(ns))
        }
        TimeSystem::Utc => {
            let offset =
                tai_minus_utc(days).ok_or_else(|| TimeError::BeforeLeapSeconds(text.into()))?;
            if leap && !ends_with_leap_second(days) {
                return Err(range());
            }
            // 23:59:60.x lies one second past 23:59:59.x of the same day's offset.
            Ok(TaiNs(ns + offset * NS_PER_S))
        }
    }
}

/// Reads a decimal number of seconds (`-12`, `0.1`, `86399.999999999`) as nanoseconds, exactly.
pub fn parse_seconds(text: &str) -> Result<i64, TimeError> {
    let bad = || TimeError::Seconds(text.to_string());
    let t = text.trim();
    let (negative, t) = match t.strip_prefix('-') {
        Some(rest) => (true, rest),
        None => (false, t.strip_prefix('+').unwrap_or(t)),
    };
    let (whole, frac) = match t.split_once('.') {
        Some((w, f)) => (w, f),
        None => (t, ""),
    };
    if whole.is_empty() && frac.is_empty() {
        return Err(bad());
    }
    let w = if whole.is_empty() {
        0
    } else {
        digits(whole).ok_or_else(bad)?
    };
    let f = if frac.is_empty() {
        0
    } else if frac.len() > 9 {
        return Err(TimeError::Precision(text.to_string()));
    } else {
        fraction_ns(frac, text).map_err(|_| bad())?
    };
    let ns = w
        .checked_mul(NS_PER_S)
        .and_then(|v| v.checked_add(f))
        .ok_or_else(|| TimeError::Overflow(text.to_string()))?;
    Ok(if negative { -ns } else { ns })
}

/// `ns` nanoseconds as decimal seconds with all nine digits (`-12.000000500`): what
/// [`parse_seconds`] reads back exactly.
pub fn format_seconds(ns: i64) -> String {
    let sign = if ns < 0 { "-" } else { "" };
    let a = ns.unsigned_abs();
    format!("{sign}{}.{:09}", a / 1_000_000_000, a % 1_000_000_000)
}

/// The TAI calendar form `YYYY-MM-DDTHH:MM:SS.fffffffff` of an instant (what AEM data lines and
/// the product's epoch header carry).
pub fn format_tai(t: TaiNs) -> String {
    match tai_text(t) {
        Some(b) => b.iter().map(|&c| char::from(c)).collect(),
        None => format_tai_slow(t),
    }
}

/// [`format_tai`] written to `out` without an allocation (the AEM writes one a row).
pub fn write_tai(out: &mut impl std::io::Write, t: TaiNs) -> std::io::Result<()> {
    match tai_text(t) {
        Some(b) => out.write_all(&b),
        None => out.write_all(format_tai_slow(t).as_bytes()),
    }
}

/// The text of [`format_tai`] for the years 0 to 9999, whose fields have fixed widths (every
/// `i64` count of nanoseconds falls in 1677 to 2262; the rest is a guard).
fn tai_text(t: TaiNs) -> Option<[u8; 29]> {
    let days = t.0.div_euclid(NS_PER_DAY);
    let of_day = t.0.rem_euclid(NS_PER_DAY);
    let (y, mo, d) = civil_from_days(days);
    if !(0..=9999).contains(&y) {
        return None;
    }
    let s = of_day / NS_PER_S;
    let mut b = *b"0000-00-00T00:00:00.000000000";
    let mut put = |at: usize, width: usize, mut v: i64| {
        for c in b[at..at + width].iter_mut().rev() {
            *c = b'0' + (v % 10) as u8;
            v /= 10;
        }
    };
    put(0, 4, y);
    put(5, 2, mo);
    put(8, 2, d);
    put(11, 2, s / 3600);
    put(14, 2, s / 60 % 60);
    put(17, 2, s % 60);
    put(20, 9, of_day % NS_PER_S);
    Some(b)
}

/// [`format_tai`] through `core::fmt`: any year, and the reference of [`tai_text`]'s test.
fn format_tai_slow(t: TaiNs) -> String {
    let days = t.0.div_euclid(NS_PER_DAY);
    let of_day = t.0.rem_euclid(NS_PER_DAY);
    let (y, mo, d) = civil_from_days(days);
    let s = of_day / NS_PER_S;
    let ns = of_day % NS_PER_S;
    format!(
        "{y:04}-{mo:02}-{d:02}T{:02}:{:02}:{:02}.{ns:09}",
        s / 3600,
        s / 60 % 60,
        s % 60
    )
}

/// The UTC calendar form `YYYY-MM-DDTHH:MM:SS.fffffffffZ` of a TAI instant (after 1972; the
/// inserted second 23:59:60 itself is shown as the next day's 00:00:00).
pub fn format_utc(t: TaiNs) -> Option<String> {
    LEAP_SECONDS.iter().rev().find_map(|&(from, offset)| {
        let utc = t.0 - offset * NS_PER_S;
        (utc.div_euclid(NS_PER_DAY) >= from).then(|| format_tai(TaiNs(utc)) + "Z")
    })
}

/// The epoch label of a product: `format_tai` without a fraction when it is zero, so the
/// simulator's `2003-10-01T00:00:00` labels stay as they are.
pub fn epoch_label(t: TaiNs) -> String {
    let full = format_tai(t);
    match full.strip_suffix(".000000000") {
        Some(short) => short.to_string(),
        None => full,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The fixed-width text equals `core::fmt`'s, byte for byte, over random instants of the
    /// whole `i64` range of nanoseconds (the years 1677 to 2262, all inside the fixed widths),
    /// its ends and the instants around the epoch.
    #[test]
    fn the_fixed_width_text_equals_core_fmt() {
        let mut x: u64 = 20261217;
        let mut next = || {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            x as i64
        };
        let mut instants = vec![i64::MIN, i64::MAX, 0, -1, 1, -NS_PER_DAY, NS_PER_DAY - 1];
        instants.extend((0..200_000).map(|_| next()));
        for t in instants {
            let t = TaiNs(t);
            assert!(tai_text(t).is_some(), "{}", t.0);
            assert_eq!(format_tai(t), format_tai_slow(t), "{}", t.0);
            let mut v = Vec::new();
            write_tai(&mut v, t).expect("write to a Vec");
            assert_eq!(v, format_tai_slow(t).into_bytes(), "{}", t.0);
        }
    }

    #[test]
    fn calendar_round_trips() {
        for text in [
            "1970-01-01T00:00:00.000000000",
            "2003-10-01T00:00:00.100000000",
            "2000-02-29T23:59:59.999999999",
            "1969-12-31T23:59:59.000000001",
            "2100-03-01T12:00:00.000000000",
        ] {
            let t = parse_iso(text, TimeSystem::Tai).unwrap();
            assert_eq!(format_tai(t), text);
        }
        // 2003-10-01 is day 12 326 after 1970-01-01 (checked against `date -d`).
        assert_eq!(
            parse_iso("2003-10-01T00:00:00", TimeSystem::Tai).unwrap(),
            TaiNs(12_326 * NS_PER_DAY)
        );
    }

    /// The Gregorian century rule: a year divisible by 100 is a leap year only if divisible by
    /// 400. 1900 and 2100, both inside the accepted years, have no 29 February; 2000 has one.
    #[test]
    fn century_years_follow_the_gregorian_rule() {
        for text in [
            "1900-02-29T00:00:00",
            "2100-02-29T00:00:00",
            "2003-02-29T00:00:00",
        ] {
            let e = parse_iso(text, TimeSystem::Tai).unwrap_err().to_string();
            assert!(e.contains("not a valid date"), "{text}: {e}");
        }
        for text in [
            "2000-02-29T00:00:00",
            "2004-02-29T00:00:00",
            "2148-02-29T00:00:00",
        ] {
            assert!(parse_iso(text, TimeSystem::Tai).is_ok(), "{text}");
        }
        let day = |text: &str| parse_iso(text, TimeSystem::Tai).unwrap().0 / NS_PER_DAY;
        // One day from 28 February to 1 March in a common century year, two in 2000.
        assert_eq!(day("1900-03-01T00:00:00") - day("1900-02-28T00:00:00"), 1);
        assert_eq!(day("2100-03-01T00:00:00") - day("2100-02-28T00:00:00"), 1);
        assert_eq!(day("2000-03-01T00:00:00") - day("2000-02-28T00:00:00"), 2);
        // The ends of the accepted years, as days from 1970 (POSIX time of 1900-01-01 is
        // −2 208 988 800 s, of 2100-01-01 4 102 444 800 s, of 2151-01-01 5 711 817 600 s).
        assert_eq!(day("1900-01-01T00:00:00"), -2_208_988_800 / 86_400);
        assert_eq!(day("2100-01-01T00:00:00"), 4_102_444_800 / 86_400);
        assert_eq!(
            parse_iso("2150-12-31T23:59:59.999999999", TimeSystem::Tai)
                .unwrap()
                .0,
            5_711_817_600 * NS_PER_S - 1
        );
        for text in ["1899-12-31T23:59:59.999999999", "2151-01-01T00:00:00"] {
            let e = parse_iso(text, TimeSystem::Tai).unwrap_err().to_string();
            assert!(e.contains("outside the years 1900–2150"), "{text}: {e}");
        }
    }

    #[test]
    fn utc_moves_onto_tai_across_a_leap_second() {
        // 2016-12-31T23:59:60 UTC exists; TAI − UTC went from 36 to 37 s after it.
        let before = parse_iso("2016-12-31T23:59:59.5Z", TimeSystem::Utc).unwrap();
        let leap = parse_iso("2016-12-31T23:59:60.5Z", TimeSystem::Utc).unwrap();
        let after = parse_iso("2017-01-01T00:00:00.5Z", TimeSystem::Utc).unwrap();
        assert_eq!(leap.0 - before.0, NS_PER_S);
        assert_eq!(after.0 - leap.0, NS_PER_S);
        let tai = parse_iso("2017-01-01T00:00:37.5", TimeSystem::Tai).unwrap();
        assert_eq!(after, tai);
        // In 2003 the offset was 32 s.
        assert_eq!(
            parse_iso("2003-10-01T00:00:00", TimeSystem::Utc).unwrap().0,
            parse_iso("2003-10-01T00:00:32", TimeSystem::Tai).unwrap().0
        );
    }

    #[test]
    fn utc_labels_invert_the_conversion() {
        for text in [
            "2003-09-30T23:59:28.000000000Z",
            "2017-01-01T00:00:00.500000000Z",
        ] {
            let t = parse_iso(text, TimeSystem::Utc).unwrap();
            assert_eq!(format_utc(t).unwrap(), text);
        }
        assert_eq!(format_utc(TaiNs(0)), None);
    }

    #[test]
    fn bad_stamps_say_why() {
        let cases = [
            ("2003-13-01T00:00:00", "not a valid date"),
            ("2003-04-31T00:00:00", "not a valid date"),
            ("2003-10-01T23:59:60Z", "not a valid date"),
            ("2003-10-01 00:00:00", "not an ISO-8601"),
            ("2003-10-01T00:00", "not an ISO-8601"),
            ("2003-10-01T00:00:00.1234567891", "more than 9 decimals"),
            ("1971-01-01T00:00:00Z", "before 1972"),
            ("2003-10-01T00:00:0x", "not an ISO-8601"),
            ("9999-12-31T23:59:59", "outside the years 1900–2150"),
        ];
        for (text, want) in cases {
            let e = parse_iso(text, TimeSystem::Utc).unwrap_err().to_string();
            assert!(e.contains(want), "{text}: {e}");
        }
        let e = parse_iso("2003-10-01T00:00:00Z", TimeSystem::Tai).unwrap_err();
        assert!(matches!(e, TimeError::ZuluInTai(_)));
    }

    #[test]
    fn decimal_seconds_are_exact() {
        assert_eq!(parse_seconds("0.1").unwrap(), 100_000_000);
        assert_eq!(
            parse_seconds("86399.999999999").unwrap(),
            86_399_999_999_999
        );
        assert_eq!(parse_seconds("-1.5").unwrap(), -1_500_000_000);
        assert_eq!(parse_seconds("12").unwrap(), 12 * NS_PER_S);
        assert_eq!(parse_seconds(".25").unwrap(), 250_000_000);
        for bad in ["", ".", "1e3", "1.2.3", "nan", "0x10", "1.0000000001"] {
            assert!(parse_seconds(bad).is_err(), "{bad}");
        }
        assert!(parse_seconds("99999999999999999").is_err());
    }
}
