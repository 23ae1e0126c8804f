//! Property tests of the input parsers (the telemetry issue): arbitrary bytes and arbitrary
//! records never panic, every rejection has a line and a reason, nothing is both accepted and
//! rejected, and every accepted record meets the library's invariants. The same parsers are
//! fuzzed by `fuzz/` (cargo-fuzz; see fuzz/README.md) outside CI.

use std::path::Path;

use padstream::attitude::to_wire;
use padstream::formats::bounded_read::read_bounded_from;
use padstream::formats::record_errors::ReadError;
use padstream::formats::recording::Recording;
use padstream::formats::sensor_input::{parse_gyro_input, parse_star_input};
use padstream::formats::telemetry_header::SensorFile;
use padstream::formats::telemetry_header::{TELEMETRY_GYRO_FORMAT, TELEMETRY_STAR_FORMAT};
use padstream::formats::validation::{InputOptions, InputReport};
use padstream::telemetry::StarReading;
use padstream::time::calendar::{TaiNs, TimeSystem, format_tai, parse_iso, parse_seconds};
use proptest::prelude::*;

const GYRO_HEADER: &str = "# padstream-telemetry-gyro/1
# time_system = UTC
# time = iso8601
# measurement = rate
# unit = deg/s
# period = 0.1
# time_tag = end
time,x,y,z,status
";

const STAR_HEADER: &str = "# padstream-telemetry-star/1
# time_system = TAI
# time = seconds
# epoch = 2003-10-01T00:00:00
# quaternion = scalar_first
# rotation = body_to_inertial
# sigma = per_axis
# sigma_unit = arcsec
time,qs,qx,qy,qz,sigma_x,sigma_y,sigma_z,status
";

const STAR_VECTOR_HEADER: &str = "# padstream-telemetry-star/1
# form = vectors
# time_system = TAI
# time = seconds
# epoch = 2003-10-01T00:00:00
# max_stars = 3
# sigma_unit = arcsec
time,status,stars,b1_x,b1_y,b1_z,r1_x,r1_y,r1_z,sigma_1,b2_x,b2_y,b2_z,r2_x,r2_y,r2_z,sigma_2,b3_x,b3_y,b3_z,r3_x,r3_y,r3_z,sigma_3
";

const GYRO_PACKAGE_HEADER: &str = "# padstream-telemetry-gyro/1
# time_system = UTC
# time = iso8601
# measurement = angle
# unit = arcsec
# period = 0.1
# gyro_axes = 0.5773502691896258 0.816496580927726 0; 0.5773502691896258 0 0.816496580927726; 0.5773502691896258 -0.816496580927726 0; 0.5773502691896258 0 -0.816496580927726
time,g1,g2,g3,g4,status_1,status_2,status_3,status_4
";

const SIM_GYRO_HEADER: &str = "# padstream-gyro/1
# epoch = 2003-10-01T00:00:00
time_ns,seq,interval_ns,dtheta_x_rad,dtheta_y_rad,dtheta_z_rad,status
";

/// 1900-01-01T00:00:00 TAI, ns from 1970: the first accepted instant.
const FIRST_NS: i64 = -2_208_988_800 * 1_000_000_000;
/// 2150-12-31T23:59:59.999999999 TAI: the last accepted instant.
const LAST_NS: i64 = 5_711_817_600 * 1_000_000_000 - 1;
/// 2100-01-01T00:00:00 TAI, around a century year without 29 February.
const Y2100_NS: i64 = 4_102_444_800 * 1_000_000_000;
const DAY_NS: i64 = 86_400 * 1_000_000_000;
const DEG: f64 = std::f64::consts::PI / 180.0;
const ARCSEC: f64 = DEG / 3600.0;

/// The records among generated lines: a line starting with `#` after the column line is a
/// comment and a blank one is skipped (docs/formats.md), so neither is a record. The
/// arbitrary-field strategies can make either (a damaged first field of `#…`).
fn records(lines: &[String]) -> u64 {
    lines
        .iter()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .count() as u64
}

/// The file of generated `lines`, or `None` when none of its records was accepted: that must
/// be the error, with the right count of data lines (a run on it would make an empty product).
fn read_or_nothing<T>(
    read: Result<SensorFile<T>, ReadError>,
    lines: &[String],
) -> Result<Option<SensorFile<T>>, TestCaseError> {
    match read {
        Ok(f) => {
            prop_assert_eq!(f.report.records, records(lines));
            prop_assert!(f.report.accepted > 0);
            Ok(Some(f))
        }
        Err(ReadError::NothingAccepted { records: n, .. }) => {
            prop_assert_eq!(n, records(lines));
            Ok(None)
        }
        Err(e) => Err(TestCaseError::fail(format!(
            "a well-formed header is always read: {e}"
        ))),
    }
}

fn check_report(r: &InputReport) {
    assert_eq!(r.accepted + r.rejected, r.records, "{r:?}");
    for b in &r.first {
        assert!(b.line >= 1);
        assert!(!b.reason.is_empty(), "{b:?}");
    }
    assert_eq!(r.by_kind.values().sum::<u64>(), r.rejected);
}

fn check_gyro(bytes: &[u8], options: &InputOptions) {
    if let Ok(f) = parse_gyro_input(bytes, "g.csv", options) {
        check_report(&f.report);
        for w in f.records.windows(2) {
            assert!(w[1].time > w[0].time);
        }
        for g in &f.records {
            assert!(g.interval_ns > 0);
            let rate = g.angle_increment_rad.abs().max() / (g.interval_ns as f64 * 1e-9);
            assert!(rate.is_finite() && rate <= options.max_rate_rad_s);
        }
    }
}

fn check_star(bytes: &[u8]) {
    let epoch = TaiNs(0);
    if let Ok(f) = parse_star_input(bytes, "s.csv", &InputOptions::default(), epoch) {
        check_report(&f.report);
        if let Some(q) = f.report.quest {
            // Every accepted frame is solved, blind, or counted as why not.
            assert_eq!(
                q.solved + q.blind + q.too_few_stars + q.degenerate,
                f.report.accepted
            );
        }
        for w in f.records.windows(2) {
            assert!(w[1].time > w[0].time);
        }
        for s in &f.records {
            if let StarReading::Valid(m) = &s.reading {
                assert!((m.attitude.into_inner().norm() - 1.0).abs() < 1e-12);
                assert!(m.attitude.w >= 0.0);
                assert!(m.sigma_rad.iter().all(|v| v.is_finite() && *v > 0.0));
            }
        }
    }
}

/// A field: usually a plausible number, sometimes something else.
fn field() -> impl Strategy<Value = String> {
    prop_oneof![
        6 => (-1.0f64..1.0).prop_map(|v| format!("{v:e}")),
        2 => any::<f64>().prop_map(|v| v.to_string()),
        1 => Just("NaN".to_string()),
        1 => Just("-inf".to_string()),
        1 => Just(String::new()),
        1 => "[ -~]{0,12}",
    ]
}

fn stamp() -> impl Strategy<Value = String> {
    prop_oneof![
        8 => (0u32..600, 0u32..10).prop_map(|(s, d)| {
            format!("2003-10-01T00:{:02}:{:02}.{d}00000000Z", s / 60, s % 60)
        }),
        1 => "[0-9T:.Z-]{0,30}",
        // Any year, month, day and clock digits: the calendar arithmetic's edges.
        1 => "[0-9]{4}-[0-9]{2}-[0-9]{2}T[0-9]{2}:[0-9]{2}:[0-9]{2}(\\.[0-9]{1,9})?Z",
        1 => (0i64..100_000).prop_map(|s| format!("{}", s)),
    ]
}

/// A star-vector line of the 3-star header: a plausible frame (unit vectors, a few arcsec),
/// with any field sometimes replaced by something else.
fn star_vector_line() -> impl Strategy<Value = String> {
    let unit = (-1.0f64..1.0, -1.0f64..1.0, 0.1f64..1.0).prop_map(|(x, y, z)| {
        let n = (x * x + y * y + z * z).sqrt();
        format!("{},{},{}", x / n, y / n, z / n)
    });
    let star = (unit.clone(), unit, 0.5f64..20.0).prop_map(|(b, r, s)| format!("{b},{r},{s}"));
    (
        0u32..600,
        prop_oneof![8 => Just("valid"), 1 => Just("sun"), 1 => Just("bogus")],
        0usize..5,
        prop::collection::vec(star, 3),
        prop::collection::vec((0usize..24, field()), 0..3),
    )
        .prop_map(|(t, status, n, stars, damage)| {
            let mut f: Vec<String> = vec![format!("{t}.0"), status.into(), n.to_string()];
            for (i, s) in stars.iter().enumerate() {
                if i < n {
                    f.extend(s.split(',').map(str::to_string));
                } else {
                    f.extend(std::iter::repeat_n(String::new(), 7));
                }
            }
            for (i, v) in damage {
                f[i] = v;
            }
            f.join(",")
        })
}

/// A gyro-package line: four accumulated angles and four statuses, sometimes damaged.
fn gyro_package_line() -> impl Strategy<Value = String> {
    (
        stamp(),
        prop::collection::vec(field(), 4),
        prop::collection::vec(status(), 4),
    )
        .prop_map(|(t, g, s)| format!("{t},{},{}", g.join(","), s.join(",")))
}

fn status() -> impl Strategy<Value = String> {
    prop_oneof![
        8 => Just("valid".to_string()),
        1 => Just("invalid".to_string()),
        1 => Just("sun".to_string()),
        1 => "[a-z]{0,8}",
    ]
}

fn gyro_line() -> impl Strategy<Value = String> {
    (stamp(), field(), field(), field(), status(), 0usize..8).prop_map(|(t, x, y, z, s, cut)| {
        let line = format!("{t},{x},{y},{z},{s}");
        // Now and then a line with a field too few or too many.
        match cut {
            0 => format!("{t},{x},{y},{z}"),
            1 => format!("{line},{x}"),
            _ => line,
        }
    })
}

fn star_line() -> impl Strategy<Value = String> {
    // Half the lines carry a unit quaternion and positive sigmas, so that records get through.
    let plausible = (
        prop::array::uniform4(-1.0f64..1.0),
        prop::array::uniform3(0.1f64..30.0),
    )
        .prop_filter("not near zero", |(q, _)| {
            q.iter().map(|v| v * v).sum::<f64>() > 0.01
        })
        .prop_map(|(q, s)| {
            let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
            let q: Vec<String> = q.iter().map(|v| format!("{:e}", v / n)).collect();
            format!("{},{:e},{:e},{:e}", q.join(","), s[0], s[1], s[2])
        });
    let arbitrary = prop::collection::vec(field(), 7).prop_map(|f| f.join(","));
    let time = prop_oneof![
        8 => (0u32..100_000).prop_map(|t| format!("{}.{}", t / 10, t % 10)),
        // Seconds anywhere in (and beyond) the nanosecond range.
        1 => any::<i64>().prop_map(|t| format!("{t}")),
        1 => (any::<i64>(), 0u32..1_000_000_000).prop_map(|(t, f)| format!("{}.{f:09}", t / 1_000_000_000)),
    ];
    (time, prop_oneof![plausible, arbitrary], status()).prop_map(|(t, f, s)| format!("{t},{f},{s}"))
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..2048), which in 0u8..6) {
        // Behind each dialect's header too, so the record parsers see the bytes.
        let prefix: &[u8] = match which {
            0 => b"",
            1 => GYRO_HEADER.as_bytes(),
            2 => STAR_HEADER.as_bytes(),
            3 => STAR_VECTOR_HEADER.as_bytes(),
            4 => GYRO_PACKAGE_HEADER.as_bytes(),
            _ => SIM_GYRO_HEADER.as_bytes(),
        };
        let all = [prefix, &bytes[..]].concat();
        check_gyro(&all, &InputOptions::default());
        check_star(&all);
        let _ = Recording::from_reader(&all[..], Path::new("r.padrec"));
        let _ = Recording::from_reader(&[&b"PADSREC\n\x02\0\0\0"[..], &bytes[..]].concat()[..], Path::new("r.padrec"));
        let text = String::from_utf8_lossy(&bytes);
        let _ = parse_iso(&text, TimeSystem::Utc);
        let _ = parse_seconds(&text);
    }

    #[test]
    fn arbitrary_gyro_records_are_accepted_or_rejected_with_a_reason(
        lines in prop::collection::vec(gyro_line(), 0..60),
        truncate in any::<bool>(),
    ) {
        let mut text = GYRO_HEADER.to_string() + &lines.join("\n");
        if !truncate {
            text.push('\n');
        }
        let f = parse_gyro_input(text.as_bytes(), "g.csv", &InputOptions::default());
        read_or_nothing(f, &lines)?;
        check_gyro(text.as_bytes(), &InputOptions::default());
    }

    #[test]
    fn arbitrary_star_records_are_accepted_or_rejected_with_a_reason(
        lines in prop::collection::vec(star_line(), 0..60),
    ) {
        let text = STAR_HEADER.to_string() + &lines.join("\n") + "\n";
        let f = parse_star_input(text.as_bytes(), "s.csv", &InputOptions::default(), TaiNs(0));
        read_or_nothing(f, &lines)?;
        check_star(text.as_bytes());
    }

    #[test]
    fn arbitrary_star_vector_frames_are_solved_or_rejected_with_a_reason(
        lines in prop::collection::vec(star_vector_line(), 0..40),
    ) {
        let text = STAR_VECTOR_HEADER.to_string() + &lines.join("\n") + "\n";
        let f = parse_star_input(text.as_bytes(), "v.csv", &InputOptions::default(), TaiNs(0));
        if let Some(f) = read_or_nothing(f, &lines)? {
            prop_assert!(f.report.quest.is_some());
        }
        check_star(text.as_bytes());
    }

    #[test]
    fn arbitrary_gyro_package_records_are_combined_or_rejected_with_a_reason(
        lines in prop::collection::vec(gyro_package_line(), 0..60),
    ) {
        let text = GYRO_PACKAGE_HEADER.to_string() + &lines.join("\n") + "\n";
        let f = parse_gyro_input(text.as_bytes(), "p.csv", &InputOptions::default());
        if let Some(f) = read_or_nothing(f, &lines)? {
            // A switch is a change of the set in use, between accepted samples in time order.
            for w in f.report.gyro_switches.windows(2) {
                prop_assert!(w[1].time_ns > w[0].time_ns);
            }
            for s in &f.report.gyro_switches {
                prop_assert_ne!(s.from, s.to);
            }
        }
        check_gyro(text.as_bytes(), &InputOptions::default());
    }

    /// The record limit: a line over it is rejected at its own line as `oversize` and every
    /// other line is read as without it; the bounded reader keeps at most limit + 1 bytes of
    /// any line, whatever its length and however the reads split it.
    #[test]
    fn lines_over_the_record_limit_are_rejected_and_bounded(
        lengths in prop::collection::vec(0usize..3000, 1..12),
        limit in 256usize..2048,
        read_size in 1usize..700,
    ) {
        let mut text = GYRO_HEADER.to_string();
        let mut over = Vec::new();
        for (i, n) in lengths.iter().enumerate() {
            let line = GYRO_HEADER.lines().count() + i + 1;
            // Time stamps rise by 0.1 s a line, so every line within the limit is accepted.
            let stamp = format!("2003-10-01T00:{:02}:{:02}.{}00000000Z", i / 600, (i / 10) % 60, i % 10);
            let padded = format!("{stamp},0.1,0.2,0.3,valid{}", " ".repeat(*n));
            if padded.len() > limit {
                over.push(line);
            }
            text += &padded;
            text.push('\n');
        }
        let bounded = read_bounded_from(
            std::io::BufReader::with_capacity(read_size, text.as_bytes()),
            limit,
        ).unwrap();
        for l in bounded.split(|&b| b == b'\n') {
            prop_assert!(l.len() <= limit + 1);
        }
        let options = InputOptions { max_record_bytes: limit, ..InputOptions::default() };
        match parse_gyro_input(&bounded, "g.csv", &options) {
            Ok(f) => {
                prop_assert_eq!(f.report.records, lengths.len() as u64);
                prop_assert_eq!(f.report.rejected, over.len() as u64);
                prop_assert_eq!(f.records.len(), lengths.len() - over.len());
                let rejected: Vec<usize> = f.report.first.iter().map(|b| b.line).collect();
                prop_assert_eq!(&rejected[..], &over[..over.len().min(rejected.len())]);
                prop_assert!(f.report.first.iter().all(|b| b.kind.name() == "oversize"));
            }
            Err(ReadError::NothingAccepted { records, .. }) => {
                prop_assert_eq!(records, lengths.len() as u64);
                prop_assert_eq!(over.len(), lengths.len());
            }
            Err(e) => return Err(TestCaseError::fail(e.to_string())),
        }
    }

    /// Well-formed gyro lines are all accepted, and each sample is what its fields say: the
    /// rate in deg/s × π/180 × the 0.1 s period, over [stamp − 0.1 s, stamp] (`time_tag =
    /// end`) on the TAI scale (UTC + 32 s in 2003), from midnight TAI (no epoch declared).
    /// 1e-15 relative: the conversion is two roundings of a product.
    #[test]
    fn well_formed_gyro_lines_are_accepted_with_their_values(
        rows in prop::collection::vec(
            (1u32..5, prop::array::uniform3(-50.0f64..50.0), any::<bool>()),
            1..60,
        ),
    ) {
        let mut text = GYRO_HEADER.to_string();
        let mut t_ds = 0u32; // tenths of a second after 00:00:00 UTC
        let mut expected = Vec::new();
        for (step, v, valid) in &rows {
            t_ds += step;
            let stamp = format!(
                "2003-10-01T00:{:02}:{:02}.{}00000000Z",
                t_ds / 600,
                (t_ds / 10) % 60,
                t_ds % 10
            );
            let status = if *valid { "valid" } else { "invalid" };
            text += &format!("{stamp},{},{},{},{status}\n", v[0], v[1], v[2]);
            // End of the interval in TAI ns from midnight TAI.
            let end_ns = (32 * 10 + t_ds as i64) * 100_000_000;
            expected.push((end_ns - 100_000_000, *v, *valid));
        }
        let f = parse_gyro_input(text.as_bytes(), "g.csv", &InputOptions::default())
            .expect("a well-formed file is read");
        prop_assert_eq!(f.report.rejected, 0, "{:?}", f.report);
        prop_assert_eq!(f.records.len(), rows.len());
        prop_assert_eq!(f.epoch, parse_iso("2003-10-01T00:00:00", TimeSystem::Tai).unwrap());
        for (g, (start_ns, v, valid)) in f.records.iter().zip(&expected) {
            prop_assert_eq!(g.time.ns(), *start_ns);
            prop_assert_eq!(g.interval_ns, 100_000_000);
            prop_assert_eq!(g.status == padstream_messages::GyroStatus::Valid, *valid);
            for (got, field) in g.angle_increment_rad.iter().zip(v) {
                let (got, want) = (*got, field * DEG * 0.1);
                prop_assert!((got - want).abs() <= 1e-15 * want.abs(), "{} vs {}", got, want);
            }
        }
    }

    /// Well-formed star lines are all accepted, and each frame is what its fields say: the
    /// scalar-first body → inertial quaternion reordered and conjugated to the canonical
    /// inertial → body, scalar-last, w ≥ 0 form; sigma in arcsec × π/648 000.
    #[test]
    fn well_formed_star_lines_are_accepted_with_their_values(
        rows in prop::collection::vec(
            (1u32..30, prop::array::uniform4(-1.0f64..1.0), prop::array::uniform3(0.1f64..30.0)),
            1..60,
        ).prop_filter("quaternions away from zero", |rows| {
            rows.iter().all(|(_, q, _)| q.iter().map(|v| v * v).sum::<f64>() > 0.01)
        }),
    ) {
        let mut text = STAR_HEADER.to_string();
        let mut t = 0u32;
        let mut expected = Vec::new();
        for (step, q, sigma) in &rows {
            t += step;
            let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
            let [qs, qx, qy, qz] = q.map(|v| v / n);
            text += &format!(
                "{t}.0,{qs},{qx},{qy},{qz},{},{},{},valid\n",
                sigma[0], sigma[1], sigma[2]
            );
            // Inertial → body is the conjugate; the sign makes w ≥ 0.
            let sign = if qs < 0.0 { -1.0 } else { 1.0 };
            expected.push((t, [-qx * sign, -qy * sign, -qz * sign, qs * sign], *sigma));
        }
        let f = parse_star_input(text.as_bytes(), "s.csv", &InputOptions::default(), TaiNs(0))
            .expect("a well-formed file is read");
        prop_assert_eq!(f.report.rejected, 0, "{:?}", f.report);
        prop_assert_eq!(f.records.len(), rows.len());
        // The file's epoch is 2003-10-01 TAI; the run's epoch here is the 1970 origin.
        let epoch = parse_iso("2003-10-01T00:00:00", TimeSystem::Tai).unwrap().0;
        for (frame, (t, q, sigma)) in f.records.iter().zip(&expected) {
            prop_assert_eq!(frame.time.ns(), epoch + *t as i64 * 1_000_000_000);
            let StarReading::Valid(m) = &frame.reading else {
                return Err(TestCaseError::fail(format!("blind frame at {t}")));
            };
            let got = to_wire(&m.attitude);
            for i in 0..4 {
                prop_assert!((got[i] - q[i]).abs() < 1e-15, "{:?} vs {:?}", got, q);
            }
            for (got, field) in m.sigma_rad.iter().zip(sigma) {
                let want = field * ARCSEC;
                prop_assert!((got - want).abs() <= 1e-15 * want);
            }
        }
    }

    /// Every instant of the accepted years, 1900-01-01 to the last ns of 2150 (POSIX times
    /// −2 208 988 800 s and 5 711 817 600 s), and often the first and last days of a century.
    #[test]
    fn calendar_stamps_round_trip(ns in prop_oneof![
        4 => FIRST_NS..=LAST_NS,
        1 => FIRST_NS..FIRST_NS + 400 * DAY_NS,
        1 => LAST_NS - 400 * DAY_NS..=LAST_NS,
        1 => Y2100_NS - 400 * DAY_NS..Y2100_NS + 400 * DAY_NS,
    ]) {
        let t = TaiNs(ns);
        prop_assert_eq!(parse_iso(&format_tai(t), TimeSystem::Tai), Ok(t));
    }
}

/// A recording of `n` gyro samples (values from `seed`) and its end, as a recorder writes it.
fn recording_bytes(n: usize, seed: u64) -> Vec<u8> {
    use padstream::formats::recording::{Header, Message, Recorder, recorded_topics};
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("r.padrec");
    let header = Header {
        launch_path: "launch/x.toml".into(),
        launch_text: "name = \"x\"".into(),
        epoch: "2003-10-01T00:00:00".into(),
        topics: recorded_topics(false, true, &[padstream_messages::topics::FilterName::EKF])
            .into_iter()
            .map(|(t, n)| (t.suffix().to_string(), n.to_string()))
            .collect(),
    };
    let mut r = Recorder::create(&path, &header).unwrap();
    for i in 0..n as u64 {
        let g = padstream_messages::wire::GyroSample {
            time_ns: (i * 100_000_000) as i64,
            seq: i,
            interval_ns: 100_000_000,
            angle_increment_rad: [(seed ^ i) as f64 * 1e-9, 2e-6, -3e-6],
            ..Default::default()
        };
        r.record(0, Message::Gyro(g)).unwrap();
    }
    r.record(1, Message::End(Default::default())).unwrap();
    r.finish().unwrap();
    std::fs::read(&path).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    /// One flipped bit anywhere in a recording is refused, never read as another recording:
    /// the magic, the version, a length, a checksum, a payload, the footer's digest. A payload
    /// or checksum flip is named by its entry (the CRC-32 catches every one-bit error).
    #[test]
    fn a_flipped_bit_anywhere_in_a_recording_is_refused(
        n in 0usize..20,
        seed in any::<u64>(),
        at in any::<prop::sample::Index>(),
        bit in 0u8..8,
    ) {
        let good = recording_bytes(n, seed);
        prop_assert!(Recording::from_reader(&good[..], Path::new("r.padrec")).is_ok());
        let i = at.index(good.len());
        let mut bad = good.clone();
        bad[i] ^= 1 << bit;
        let e = Recording::from_reader(&bad[..], Path::new("r.padrec"));
        prop_assert!(e.is_err(), "bit {} of byte {} flipped and the file was read", bit, i);
        let e = e.unwrap_err().to_string();
        prop_assert!(!e.contains('{'), "not a sentence: {}", e);
    }

    /// Any text as a launch file is read or refused with a message naming the file.
    #[test]
    fn arbitrary_launch_text_is_read_or_refused(text in "(\\PC|\n){0,400}", which in 0u8..2) {
        let base = "name = \"t\"\nspeed = \"max\"\nout = \"o\"\n[source]\nscenario = \"s.toml\"\n";
        let text = if which == 0 { text } else { format!("{base}{text}") };
        if let Err(e) = padstream::launch::Launch::from_text(&text, Path::new("x.toml")) {
            prop_assert!(e.to_string().starts_with("x.toml: "), "{}", e);
        }
    }
}

#[test]
fn the_headers_above_are_the_dialects() {
    assert!(GYRO_HEADER.starts_with(TELEMETRY_GYRO_FORMAT));
    assert!(STAR_HEADER.starts_with(TELEMETRY_STAR_FORMAT));
    assert!(STAR_VECTOR_HEADER.starts_with(TELEMETRY_STAR_FORMAT));
    assert!(GYRO_PACKAGE_HEADER.starts_with(TELEMETRY_GYRO_FORMAT));
}
