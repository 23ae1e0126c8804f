//! Where a run's filter tuning comes from: a base (Table 6.1, or the simulated scenario's own
//! gyro noise), then a tuning file (`[filter] tuning = "FILE"`, e.g. what `padstream noise
//! --emit-filter-config` prints), then the keys written in the launch file's `[filter]`. Each
//! layer sets only the keys it names; the rest keep the layer below.
//!
//! Keys are partial on purpose: a file that names only `[noise] rate_random_walk` must not
//! zero the angle random walk, which is what deserialising a whole [`FilterTuning`] with
//! defaults would do.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::estimators::FilterTuning;
use crate::sensors::gyro_model::GyroNoise;

/// Why a tuning cannot be used; names the file (or launch file) and the key.
#[derive(Debug, thiserror::Error)]
pub enum TuningError {
    /// The tuning file could not be read.
    #[error("{file}: cannot read tuning file: {source}")]
    Io {
        /// The tuning file.
        file: String,
        /// The underlying error.
        source: std::io::Error,
    },
    /// Not valid TOML, or an unknown or mistyped key.
    #[error("{origin}: {reason}")]
    Parse {
        /// The tuning file, or the launch file's `[filter]`.
        origin: String,
        /// What the parser said.
        reason: String,
    },
    /// A key has an unusable value.
    #[error("{origin}: key `{key}`: {reason}")]
    Invalid {
        /// The tuning file, or the launch file's `[filter]`.
        origin: String,
        /// Dotted key.
        key: String,
        /// Why.
        reason: String,
    },
}

/// The `[noise]` keys of a tuning layer (the vocabulary of [`GyroNoise`]), each optional.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseKeys {
    /// Angle white noise Q, rad (not used by the EKF; kept so a noise report reads whole).
    pub angle_white_noise: Option<f64>,
    /// Angle random walk N (σ_v), rad/s^½.
    pub angle_random_walk: Option<f64>,
    /// Rate random walk K (σ_u), rad/s^{3/2}.
    pub rate_random_walk: Option<f64>,
}

/// One layer of tuning: the keys of [`FilterTuning`] it sets, each optional.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TuningKeys {
    /// Gyro noise keys.
    pub noise: Option<NoiseKeys>,
    /// Scale-factor random-walk density, s^-½.
    pub scale_factor_walk: Option<f64>,
    /// Misalignment random-walk density, s^-½.
    pub misalignment_walk: Option<f64>,
    /// Initial 1-sigma of each bias component, rad/s.
    pub initial_bias_sigma: Option<f64>,
    /// Initial 1-sigma of each scale factor and misalignment (dimensionless).
    pub initial_calibration_sigma: Option<f64>,
    /// Initial 1-sigma of each attitude error component, rad (absent: the first star frame's).
    pub initial_attitude_sigma: Option<f64>,
}

impl TuningKeys {
    /// Parses and checks a layer; `origin` names it in errors.
    pub fn from_text(text: &str, origin: &str) -> Result<TuningKeys, TuningError> {
        let keys: TuningKeys = toml::from_str(text).map_err(|e| TuningError::Parse {
            origin: origin.to_string(),
            reason: e.to_string().trim_end().to_string(),
        })?;
        keys.check(origin)?;
        Ok(keys)
    }

    /// The layer of every key of `t`: written inline, it reproduces `t` on any base.
    pub fn all_of(t: &FilterTuning) -> TuningKeys {
        TuningKeys {
            noise: Some(NoiseKeys {
                angle_white_noise: Some(t.noise.angle_white_noise),
                angle_random_walk: Some(t.noise.angle_random_walk),
                rate_random_walk: Some(t.noise.rate_random_walk),
            }),
            scale_factor_walk: Some(t.scale_factor_walk),
            misalignment_walk: Some(t.misalignment_walk),
            initial_bias_sigma: Some(t.initial_bias_sigma),
            initial_calibration_sigma: Some(t.initial_calibration_sigma),
            initial_attitude_sigma: t.initial_attitude_sigma,
        }
    }

    /// Every value finite; the noise densities the filter runs on and the initial sigmas
    /// positive (a zero one collapses the covariance and the filter stops taking stars).
    pub fn check(&self, origin: &str) -> Result<(), TuningError> {
        let invalid = |key: &str, reason: String| TuningError::Invalid {
            origin: origin.to_string(),
            key: key.to_string(),
            reason,
        };
        for (key, value, positive) in self.entries() {
            let Some(v) = value else { continue };
            if !v.is_finite() {
                return Err(invalid(key, format!("{v} is not a finite number")));
            }
            if positive && v <= 0.0 {
                return Err(invalid(key, format!("{v} is not positive")));
            }
            if v < 0.0 {
                return Err(invalid(key, format!("{v} is negative")));
            }
        }
        Ok(())
    }

    /// The dotted names of the keys this layer sets.
    pub fn given(&self) -> Vec<&'static str> {
        self.entries()
            .into_iter()
            .filter(|(_, v, _)| v.is_some())
            .map(|(k, _, _)| k)
            .collect()
    }

    /// `t` with this layer's keys replaced.
    pub fn apply(&self, t: &FilterTuning) -> FilterTuning {
        let n = self.noise.unwrap_or_default();
        FilterTuning {
            noise: GyroNoise {
                angle_white_noise: n.angle_white_noise.unwrap_or(t.noise.angle_white_noise),
                angle_random_walk: n.angle_random_walk.unwrap_or(t.noise.angle_random_walk),
                rate_random_walk: n.rate_random_walk.unwrap_or(t.noise.rate_random_walk),
            },
            scale_factor_walk: self.scale_factor_walk.unwrap_or(t.scale_factor_walk),
            misalignment_walk: self.misalignment_walk.unwrap_or(t.misalignment_walk),
            initial_bias_sigma: self.initial_bias_sigma.unwrap_or(t.initial_bias_sigma),
            initial_calibration_sigma: self
                .initial_calibration_sigma
                .unwrap_or(t.initial_calibration_sigma),
            initial_attitude_sigma: self.initial_attitude_sigma.or(t.initial_attitude_sigma),
        }
    }

    /// (dotted key, value, whether it must be positive rather than merely non-negative).
    fn entries(&self) -> [(&'static str, Option<f64>, bool); 8] {
        let n = self.noise.unwrap_or_default();
        [
            ("noise.angle_white_noise", n.angle_white_noise, false),
            ("noise.angle_random_walk", n.angle_random_walk, true),
            ("noise.rate_random_walk", n.rate_random_walk, true),
            ("scale_factor_walk", self.scale_factor_walk, false),
            ("misalignment_walk", self.misalignment_walk, false),
            ("initial_bias_sigma", self.initial_bias_sigma, true),
            (
                "initial_calibration_sigma",
                self.initial_calibration_sigma,
                true,
            ),
            ("initial_attitude_sigma", self.initial_attitude_sigma, true),
        ]
    }
}

/// The layer a tuning starts from.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum TuningBase {
    /// The dissertation's Table 6.1 noise and algorithms.md §4's calibration defaults.
    Table61,
    /// The simulated scenario's own `[gyro.noise]` (angle and rate random walk), the other
    /// keys at their defaults.
    Scenario {
        /// The scenario file.
        file: String,
    },
}

/// A resolved tuning and where each part of it came from (summary.json's `tuning`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Tuning {
    /// The values the filter and the batch run with.
    pub values: FilterTuning,
    /// The layer below the others.
    pub base: TuningBase,
    /// The tuning file, if any, and the keys it set.
    pub file: Option<(String, Vec<&'static str>)>,
    /// The keys written in the launch file's `[filter]`.
    pub inline: Vec<&'static str>,
}

impl Tuning {
    /// Table 6.1 and nothing over it.
    pub fn table_6_1() -> Tuning {
        Tuning {
            values: FilterTuning::default(),
            base: TuningBase::Table61,
            file: None,
            inline: Vec::new(),
        }
    }

    /// The base for a simulated scenario with gyro noise `noise` (file `file`): its angle and
    /// rate random walk when both are positive, else Table 6.1 (a noiseless simulation gives
    /// the filter nothing to run on).
    pub fn of_scenario(noise: &GyroNoise, file: &str) -> Tuning {
        if !(noise.angle_random_walk > 0.0 && noise.rate_random_walk > 0.0) {
            return Tuning::table_6_1();
        }
        Tuning {
            values: FilterTuning {
                noise: *noise,
                ..FilterTuning::default()
            },
            base: TuningBase::Scenario {
                file: file.to_string(),
            },
            file: None,
            inline: Vec::new(),
        }
    }

    /// This tuning with a file's layer and then the inline layer over it.
    pub fn layered(mut self, file: Option<(&Path, &TuningKeys)>, inline: &TuningKeys) -> Tuning {
        if let Some((path, keys)) = file {
            self.values = keys.apply(&self.values);
            self.file = Some((path.display().to_string(), keys.given()));
        }
        self.values = inline.apply(&self.values);
        self.inline = inline.given();
        self
    }

    /// summary.json's `tuning`: the values (rad, rad/s, s-based densities) and their sources.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "values": self.values,
            "base": self.base,
            "file": self.file.as_ref().map(|(f, keys)| serde_json::json!({"path": f, "keys": keys})),
            "inline": self.inline,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_partial_layer_changes_only_its_keys() {
        let keys = TuningKeys::from_text("[noise]\nrate_random_walk = 1e-10\n", "t.toml").unwrap();
        let t = keys.apply(&FilterTuning::default());
        assert_eq!(t.noise.rate_random_walk, 1e-10);
        assert_eq!(
            t.noise.angle_random_walk,
            FilterTuning::default().noise.angle_random_walk
        );
        assert_eq!(keys.given(), vec!["noise.rate_random_walk"]);
    }

    #[test]
    fn every_key_of_a_tuning_reproduces_it_on_another_base() {
        let mut t = FilterTuning::default();
        t.noise.rate_random_walk = 1.547e-10;
        t.initial_attitude_sigma = Some(1e-5);
        t.scale_factor_walk = 3e-9;
        let text = toml::to_string(&TuningKeys::all_of(&t)).unwrap();
        let back = TuningKeys::from_text(&text, "x").unwrap();
        let mut other = FilterTuning::default();
        other.noise.angle_random_walk = 1.0;
        assert_eq!(back.apply(&other), t);
    }

    #[test]
    fn bad_values_name_the_key() {
        for (text, key) in [
            (
                "[noise]\nangle_random_walk = 0.0\n",
                "noise.angle_random_walk",
            ),
            ("scale_factor_walk = -1e-9\n", "scale_factor_walk"),
            ("initial_bias_sigma = nan\n", "initial_bias_sigma"),
        ] {
            let e = TuningKeys::from_text(text, "t.toml")
                .unwrap_err()
                .to_string();
            assert!(e.starts_with("t.toml: key `") && e.contains(key), "{e}");
        }
        let e = TuningKeys::from_text("nosie = 1\n", "t.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("nosie"), "{e}");
    }

    #[test]
    fn a_noiseless_scenario_falls_back_to_table_6_1() {
        assert_eq!(
            Tuning::of_scenario(&GyroNoise::default(), "s.toml"),
            Tuning::table_6_1()
        );
        let hrg = GyroNoise {
            rate_random_walk: GyroNoise::HRG_RATE_RANDOM_WALK,
            ..GyroNoise::TABLE_6_1
        };
        let t = Tuning::of_scenario(&hrg, "s.toml");
        assert_eq!(t.values.noise, hrg);
        assert_eq!(
            t.base,
            TuningBase::Scenario {
                file: "s.toml".into()
            }
        );
    }
}
