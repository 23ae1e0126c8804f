//! Every deviation of `padstream noise` against published values (NIST SP 1065's NBS14 sets)
//! and against allantools 2024.6 run once on the same files (tests/data/allantools/, with the
//! script that made the expected values): the deviations, the noise identified per τ, the
//! EDF of each estimator and the confidence intervals. And MDEV's precision at 10⁷ points.

use std::path::Path;

use padstream::formats::validation::InputOptions;
use padstream::noise::allan::Series;
use padstream::noise::deviations::{Deviation, deviation, deviation_at};
use padstream::noise::edf::{ONE_SIGMA, confidence_interval};
use padstream::noise::input::{DataKind, ReadSpec};
use padstream::noise::noise_id::identify;
use padstream::noise::read::read_input;
use padstream::noise::table::segment_edf;
use serde_json::Value;

fn json(path: &str) -> Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path}: {e}"));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{path}: {e}"))
}

fn read(path: &str, kind: DataKind, tau0: f64, column: Option<&str>) -> Series {
    let spec = ReadSpec {
        kind: Some(kind),
        columns: column.map(|c| vec![c.to_string()]).unwrap_or_default(),
        tau0: Some(tau0),
        units: None,
    };
    let data = read_input(Path::new(path), &spec, &InputOptions::default())
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(data.axes.len(), 1, "{path}");
    assert_eq!(data.axes[0].segments.len(), 1, "{path}: one segment");
    data.axes[0].clone()
}

fn rel(a: f64, b: f64) -> f64 {
    ((a - b) / b).abs()
}

/// The published values have 7 significant digits: 1e-6 relative is their rounding.
#[test]
fn nbs14_published_values() {
    let r = json("../shared/testdata/allan/nbs14_reference.json");
    let d = "../shared/testdata/allan";
    let mut checked = 0;
    for set in r["datasets"].as_array().unwrap() {
        let id = set["id"].as_str().unwrap();
        let series = if id == "nbs14_10" {
            read(
                &format!("{d}/nbs14_10_phase.txt"),
                DataKind::Phase,
                1.0,
                None,
            )
        } else {
            read(
                &format!("{d}/nbs14_1000_freq.txt"),
                DataKind::Frequency,
                1.0,
                None,
            )
        };
        for (name, values) in set["deviations"].as_object().unwrap() {
            let dev = Deviation::parse(name).unwrap_or_else(|| panic!("{name}"));
            for v in values.as_array().unwrap() {
                let m = v["m"].as_u64().unwrap() as usize;
                let want = v["value"].as_f64().unwrap();
                let got = deviation_at(&series, dev, m).unwrap().value;
                assert!(rel(got, want) < 1e-6, "{id} {name} m={m}: {got} vs {want}");
                checked += 1;
            }
        }
    }
    assert_eq!(checked, 25, "adev, oadev, mdev, tdev, totdev of both sets");
}

/// allantools computes in plain double sums (numpy's cumsum and sum): its values and ours
/// differ by rounding only (seen < 1e-13 relative); 1e-12 leaves room for that and none for
/// a wrong term, count or normalisation (each would be ≥ 1e-4 on these sizes). EDF and
/// intervals are closed formulas and χ² quantiles (scipy's and ours both exact to ~1e-14):
/// 1e-9.
#[test]
fn allantools_reference_values() {
    let r = json("tests/data/allantools/reference.json");
    let mut counts = [0usize; 4];
    for f in r["files"].as_array().unwrap() {
        let id = f["id"].as_str().unwrap();
        let kind = match f["kind"].as_str().unwrap() {
            "phase" => DataKind::Phase,
            _ => DataKind::Frequency,
        };
        let tau0 = f["tau0"].as_f64().unwrap();
        let column = f["column"].as_u64().map(|c| (c + 1).to_string());
        let series = read(f["path"].as_str().unwrap(), kind, tau0, column.as_deref());
        let n = f["phase_points"].as_u64().unwrap() as usize;
        assert_eq!(series.points(), n, "{id}");
        for (name, values) in f["deviations"].as_object().unwrap() {
            let dev = Deviation::parse(name).unwrap();
            for v in values.as_array().unwrap() {
                let m = v["m"].as_u64().unwrap() as usize;
                if m > dev.max_factor(n) {
                    continue; // allantools goes to m < N for TOTDEV; we stop at T/2.
                }
                let p = deviation_at(&series, dev, m).unwrap();
                let want = v["value"].as_f64().unwrap();
                assert!(
                    rel(p.value, want) < 1e-12,
                    "{id} {name} m={m}: {:e} vs {want:e} ({:.1e})",
                    p.value,
                    rel(p.value, want)
                );
                if !matches!(dev, Deviation::Totdev) {
                    assert_eq!(
                        p.terms as u64,
                        v["n"].as_u64().unwrap(),
                        "{id} {name} m={m}"
                    );
                }
                counts[0] += 1;
            }
        }
        let x = &series.segments[0];
        for row in f["noise_id"].as_array().unwrap() {
            let m = row["m"].as_u64().unwrap() as usize;
            for dmax in [2u32, 3] {
                let got = identify(x, m, dmax);
                let want = &row[format!("dmax{dmax}")];
                match (got, want.is_null()) {
                    (None, true) => {}
                    (Some(g), false) => {
                        assert_eq!(
                            i64::from(g.alpha),
                            want["alpha"].as_i64().unwrap(),
                            "{id} m={m}"
                        );
                        assert_eq!(i64::from(g.d), want["d"].as_i64().unwrap(), "{id} m={m}");
                        let rho = want["rho"].as_f64().unwrap();
                        assert!(
                            (g.rho - rho).abs() < 1e-9,
                            "{id} m={m}: ρ {} vs {rho}",
                            g.rho
                        );
                        counts[1] += 1;
                    }
                    (g, _) => panic!("{id} m={m} dmax {dmax}: {g:?} vs {want}"),
                }
            }
            for (name, want) in row["edf"].as_object().unwrap() {
                let dev = Deviation::parse(name).unwrap();
                let key = format!("dmax{}", dev.difference_order());
                let alpha = row[&key]["alpha"].as_i64().unwrap() as i32;
                let got = segment_edf(dev, alpha, m, n).unwrap();
                let want = want.as_f64().unwrap();
                assert!(
                    rel(got, want) < 1e-9,
                    "{id} {name} m={m}: EDF {got} vs {want}"
                );
                counts[2] += 1;
                if let Some(ci) = row["ci"].get(name) {
                    let value = deviation_at(&series, dev, m).unwrap().value;
                    let (lo, hi) = confidence_interval(value, got, ONE_SIGMA);
                    let (wl, wh) = (ci[0].as_f64().unwrap(), ci[1].as_f64().unwrap());
                    assert!(
                        rel(lo, wl) < 1e-9 && rel(hi, wh) < 1e-9,
                        "{id} {name} m={m}: CI"
                    );
                    counts[3] += 1;
                }
            }
        }
    }
    // Deviation values, noise identifications, EDFs, intervals compared.
    assert!(
        counts[0] > 250 && counts[1] > 30 && counts[2] > 150 && counts[3] > 100,
        "{counts:?}"
    );
}

/// Double-double (≈ 32 digits) arithmetic for the MDEV reference.
#[derive(Clone, Copy)]
struct Dd(f64, f64);

impl Dd {
    fn two_sum(a: f64, b: f64) -> Dd {
        let s = a + b;
        let bb = s - a;
        Dd(s, (a - (s - bb)) + (b - bb))
    }
    fn add(self, o: Dd) -> Dd {
        let s = Dd::two_sum(self.0, o.0);
        let t = s.1 + self.1 + o.1;
        Dd::two_sum(s.0, t)
    }
    fn from(v: f64) -> Dd {
        Dd(v, 0.0)
    }
    fn neg(self) -> Dd {
        Dd(-self.0, -self.1)
    }
    fn square(self) -> Dd {
        let p = self.0 * self.0;
        let e = self.0.mul_add(self.0, -p) + 2.0 * self.0 * self.1;
        Dd::two_sum(p, e)
    }
}

/// MDEV of 10⁷ points of white-FM phase (a gyro's angle random walk, integrated) against the
/// same sums in double-double: the sliding, compensated inner sums keep it to ~1e-13; the
/// double cumulative sum it replaced was 4.5e-5 off here. 1e-12 is the bound.
#[test]
fn mdev_is_exact_at_ten_million_points() {
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};
    let mut rng = rand_chacha::ChaCha20Rng::seed_from_u64(5);
    let rate: Vec<f64> = (0..10_000_000)
        .map(|_| {
            let z: f64 = StandardNormal.sample(&mut rng);
            1e-3 + 2.4e-7 * z
        })
        .collect();
    // The phase as a file would hold it: a ramp (1e-3 rad/s bias) plus the walk.
    let mut x = Vec::with_capacity(rate.len() + 1);
    let mut acc = 0.0;
    x.push(acc);
    for y in &rate {
        acc += 0.1 * y;
        x.push(acc);
    }
    let series = Series::from_angle(0.1, x.clone());
    let factors = [1, 7, 256, 65_536, 1 << 21];
    let fast = deviation(&series, Deviation::Mdev, &factors);
    assert_eq!(fast.len(), factors.len());
    for p in &fast {
        let m = p.m;
        let d2 = |i: usize| {
            Dd::from(x[i + 2 * m])
                .add(Dd::from(x[i + m]).neg())
                .add(Dd::from(x[i + m]).neg())
                .add(Dd::from(x[i]))
        };
        let mut inner = Dd::from(0.0);
        for i in 0..m {
            inner = inner.add(d2(i));
        }
        let count = x.len() - 3 * m + 1;
        let mut total = inner.square();
        for j in 0..count - 1 {
            inner = inner.add(d2(j + m)).add(d2(j).neg());
            total = total.add(inner.square());
        }
        let tau = m as f64 * 0.1;
        let want = ((total.0 + total.1) / (2.0 * (m * m) as f64 * tau * tau * count as f64)).sqrt();
        assert!(
            rel(p.value, want) < 1e-12,
            "m {m}: {:e} vs {want:e} ({:.1e})",
            p.value,
            rel(p.value, want)
        );
    }
}
