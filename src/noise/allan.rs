//! Overlapping Allan deviation of the rate, from angle samples (IEEE Std 952-1997 Annex C).

/// The overlapping Allan deviation of the rate at `τ = m τ0` from angle samples `theta` taken
/// every `tau0` seconds (algorithms.md §9):
/// `σ²(τ) = Σ_{k=1}^{N−2m} (θ_{k+2m} − 2θ_{k+m} + θ_k)² / (2 τ² (N − 2m))`.
///
/// Angle in rad gives rad/s. `None` when `m == 0` or there are fewer than `2m + 1` samples.
/// O(N) per τ.
pub fn overlapping_adev_from_angle(theta: &[f64], tau0: f64, m: usize) -> Option<f64> {
    if m == 0 || theta.len() < 2 * m + 1 {
        return None;
    }
    let terms = theta.len() - 2 * m;
    let sum: f64 = (0..terms)
        .map(|k| {
            let d = theta[k + 2 * m] - 2.0 * theta[k + m] + theta[k];
            d * d
        })
        .sum();
    let tau = m as f64 * tau0;
    Some((sum / (2.0 * tau * tau * terms as f64)).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// NIST SP 1065 reference values for the NBS14 10-point set (phase form, τ0 = 1 s).
    #[test]
    fn nbs14_overlapping_adev() {
        let text = std::fs::read_to_string("../shared/testdata/allan/nbs14_10_phase.txt")
            .expect("shared test data ../shared/testdata/allan/nbs14_10_phase.txt");
        let json = std::fs::read_to_string("../shared/testdata/allan/nbs14_reference.json")
            .expect("shared test data ../shared/testdata/allan/nbs14_reference.json");
        let phase: Vec<f64> = text
            .lines()
            .filter(|l| !l.trim_start().starts_with('#'))
            .flat_map(str::split_whitespace)
            .map(|w| w.parse().expect("a number"))
            .collect();
        assert_eq!(phase.len(), 10, "the NBS14 set has 10 points");
        let reference: serde_json::Value = serde_json::from_str(&json).unwrap();
        let mut checked = 0;
        for m in 1..=4 {
            let want = find_reference(&reference, "oadev", m);
            if let Some(want) = want {
                let got = overlapping_adev_from_angle(&phase, 1.0, m).unwrap();
                // The published values have 7 significant digits.
                assert!(
                    ((got - want) / want).abs() < 1e-6,
                    "m = {m}: {got} vs {want}"
                );
                checked += 1;
            }
        }
        assert!(
            checked >= 2,
            "reference file layout not understood: {reference}"
        );
    }

    /// `datasets[id = nbs14_10].deviations[key][m = m].value`.
    fn find_reference(v: &serde_json::Value, key: &str, m: usize) -> Option<f64> {
        v["datasets"]
            .as_array()?
            .iter()
            .find(|d| d["id"] == "nbs14_10")?["deviations"][key]
            .as_array()?
            .iter()
            .find(|e| e["m"].as_u64() == Some(m as u64))?["value"]
            .as_f64()
    }
}
