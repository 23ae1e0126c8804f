//! A channel's phase in contiguous segments, the phase of rate data, and the averaging-time
//! grids. The gyro analogy: angle ↔ phase, rate ↔ fractional frequency.

/// One axis of gyro data, in contiguous segments of angle samples (rad) every `tau0` seconds.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Sample interval, s.
    pub tau0: f64,
    /// Contiguous runs of angle samples (phase), rad.
    pub segments: Vec<Vec<f64>>,
}

impl Series {
    /// A series from contiguous angle samples.
    pub fn from_angle(tau0: f64, angle: Vec<f64>) -> Series {
        Series {
            tau0,
            segments: vec![angle],
        }
    }

    /// A series from contiguous rate samples (rad/s): the phase of the rate less its mean
    /// (see [`integrate`]), one more point than rates.
    pub fn from_rate(tau0: f64, rate: &[f64]) -> Series {
        Series::from_angle(tau0, integrate(tau0, rate))
    }

    /// Number of angle points in the longest segment.
    pub fn longest(&self) -> usize {
        self.segments.iter().map(Vec::len).max().unwrap_or(0)
    }

    /// Total number of angle points.
    pub fn points(&self) -> usize {
        self.segments.iter().map(Vec::len).sum()
    }
}

/// The phase of rate samples for the deviations: `x_0 = 0, x_{k+1} = x_k + τ0 (y_k − ȳ)`,
/// summed compensated. Every deviation is blind to a linear phase, so removing the mean rate
/// changes none of them, while it keeps `x` small: a gyro bias or Earth rate integrated over
/// 10⁷ samples would otherwise cost the differences six digits.
pub fn integrate(tau0: f64, rate: &[f64]) -> Vec<f64> {
    let mean = mean_compensated(rate);
    let mut x = Vec::with_capacity(rate.len() + 1);
    let (mut s, mut c) = (0.0f64, 0.0f64);
    x.push(0.0);
    for &y in rate {
        let v = tau0 * (y - mean);
        let t = s + v;
        c += if s.abs() >= v.abs() {
            (s - t) + v
        } else {
            (v - t) + s
        };
        s = t;
        x.push(s + c);
    }
    x
}

/// The mean of `v`, summed compensated (0 for no samples).
fn mean_compensated(v: &[f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let (mut s, mut c) = (0.0f64, 0.0f64);
    for &y in v {
        let t = s + y;
        c += if s.abs() >= y.abs() {
            (s - t) + y
        } else {
            (y - t) + s
        };
        s = t;
    }
    (s + c) / v.len() as f64
}

/// Which averaging times to evaluate.
#[derive(Debug, Clone, PartialEq)]
pub enum TauGrid {
    /// m = 1, 2, 4, 8, …
    Octave,
    /// `n` values of m per decade, log-spaced, rounded and deduplicated.
    PerDecade(u32),
    /// 1, 2, 4, 10, 20, 40, 100, … (Stable32's and allantools' "decade").
    Decade,
    /// Every m = 1, 2, 3, … (O(N²) in all for most deviations).
    All,
    /// Explicit averaging times, s (rounded to whole multiples of τ0).
    Explicit(Vec<f64>),
}

impl TauGrid {
    /// The averaging factors m ≥ 1 with m ≤ `max_m`, ascending.
    pub fn factors(&self, tau0: f64, max_m: usize) -> Vec<usize> {
        let mut m: Vec<usize> = match self {
            TauGrid::Octave => (0..64)
                .map(|k| 1usize << k)
                .take_while(|&m| m <= max_m)
                .collect(),
            TauGrid::PerDecade(n) => {
                let n = f64::from((*n).max(1));
                (0..)
                    .map(|k| 10f64.powf(f64::from(k) / n).round() as usize)
                    .take_while(|&m| m <= max_m)
                    .collect()
            }
            TauGrid::Decade => (0..20)
                .flat_map(|k| [1, 2, 4].map(|f| f * 10usize.pow(k)))
                .take_while(|&m| m <= max_m)
                .collect(),
            TauGrid::All => (1..=max_m).collect(),
            TauGrid::Explicit(taus) => taus
                .iter()
                .filter(|t| t.is_finite() && **t > 0.0)
                .map(|t| (t / tau0).round().max(1.0) as usize)
                .filter(|&m| m <= max_m)
                .collect(),
        };
        m.sort_unstable();
        m.dedup();
        m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grids() {
        assert_eq!(TauGrid::Octave.factors(0.1, 40), vec![1, 2, 4, 8, 16, 32]);
        assert_eq!(
            TauGrid::PerDecade(3).factors(0.1, 100),
            vec![1, 2, 5, 10, 22, 46, 100]
        );
        assert_eq!(
            TauGrid::Explicit(vec![0.1, 1.0, 1.04]).factors(0.1, 100),
            vec![1, 10]
        );
    }
}
