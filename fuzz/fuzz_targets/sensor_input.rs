//! Any bytes as a gyro or star file of either dialect, alone and behind each dialect's header
//! (including the star-vector and gyro-package forms).
//! The parsers must return (records and reasons, or a whole-file error), never panic.

#![no_main]

use libfuzzer_sys::fuzz_target;
use padstream::formats::sensor_input::{parse_gyro_input, parse_star_input};
use padstream::time::calendar::{TaiNs, TimeSystem, parse_iso, parse_seconds};
use padstream::formats::validation::{InputOptions, OnBadRecord};

const HEADERS: [&[u8]; 6] = [
    b"",
    b"# padstream-telemetry-gyro/1\n# time_system = UTC\n# time = iso8601\n# measurement = angle\n# unit = arcsec\n# period = 0.1\ntime,x,y,z,status\n",
    b"# padstream-telemetry-star/1\n# time_system = TAI\n# time = seconds\n# epoch = 2003-10-01T00:00:00\n# quaternion = scalar_last\n# rotation = inertial_to_body\n# sigma = cross_boresight\n# sigma_unit = rad\ntime,qx,qy,qz,qs,sigma_cross,sigma_boresight,status\n",
    b"# padstream-star/1\n# epoch = 2003-10-01T00:00:00\ntime_ns,seq,q_x,q_y,q_z,q_w,sigma_x_rad,sigma_y_rad,sigma_z_rad,status\n",
    b"# padstream-telemetry-star/1\n# form = vectors\n# time_system = TAI\n# time = seconds\n# epoch = 2003-10-01T00:00:00\n# max_stars = 2\n# sigma_unit = rad\ntime,status,stars,b1_x,b1_y,b1_z,r1_x,r1_y,r1_z,sigma_1,b2_x,b2_y,b2_z,r2_x,r2_y,r2_z,sigma_2\n",
    b"# padstream-telemetry-gyro/1\n# time_system = TAI\n# time = seconds\n# epoch = 2003-10-01T00:00:00\n# measurement = increment\n# unit = rad\n# period = 0.1\n# time_tag = start\n# gyro_axes = 0.5773502691896258 0.816496580927726 0; 0.5773502691896258 0 0.816496580927726; 0.5773502691896258 -0.816496580927726 0; 0.5773502691896258 0 -0.816496580927726\ntime,g1,g2,g3,g4,status_1,status_2,status_3,status_4\n",
];

fuzz_target!(|data: &[u8]| {
    let Some((&selector, rest)) = data.split_first() else {
        return;
    };
    let header = HEADERS[usize::from(selector) % HEADERS.len()];
    let bytes = [header, rest].concat();
    for policy in [OnBadRecord::Skip, OnBadRecord::Fail] {
        let options = InputOptions {
            on_bad_record: policy,
            ..InputOptions::default()
        };
        if let Ok(f) = parse_gyro_input(&bytes, "gyro.csv", &options) {
            assert_eq!(f.report.accepted + f.report.rejected, f.report.records);
        }
        if let Ok(f) = parse_star_input(&bytes, "star.csv", &options, TaiNs(0)) {
            assert_eq!(f.report.accepted + f.report.rejected, f.report.records);
        }
    }
    let text = String::from_utf8_lossy(rest);
    let _ = parse_iso(&text, TimeSystem::Utc);
    let _ = parse_seconds(&text);
});
