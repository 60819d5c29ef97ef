//! The MPPI configuration, its reference preset and its validation.

use crate::error::PlanError;
use serde::{Deserialize, Serialize};

/// Settings of TD-MPC2's MPPI planner (paper Sec. "Model-Based Control with Variable Graphs").
///
/// The action dimension is not a setting: it is the current morphology's actuator count,
/// read from the model at each planning call.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MppiConfig {
    /// Planning horizon `K` (steps of the model rollout).
    pub horizon: usize,
    /// Refinement iterations of the sampling distribution per decision.
    pub iterations: usize,
    /// Candidate action sequences per iteration (`N_sample`), policy trajectories included.
    pub samples: usize,
    /// Candidates kept for the distribution update.
    pub elites: usize,
    /// Candidates rolled out with the policy prior (slots `0..policy_samples`, fixed across
    /// the iterations of one decision); 0 for a model without a prior.
    pub policy_samples: usize,
    /// Multiplier of the value in the elite weights `exp(temperature · (v − max v))` (an
    /// inverse temperature, as in TD-MPC2's code).
    pub temperature: f32,
    /// Lower clamp of the per-dimension sampling standard deviation.
    pub min_std: f32,
    /// Upper clamp of the standard deviation, and its value at the start of every decision.
    pub max_std: f32,
    /// Discount `γ` of the planning objective.
    pub discount: f32,
}

impl MppiConfig {
    /// The planning step of `docs/reference-workload.md`: horizon 3, 6 iterations, 512 samples,
    /// 64 elites, 24 policy samples, temperature 0.5, std clamp [0.05, 2], discount 0.99
    /// (TD-MPC2's defaults).
    pub fn reference() -> MppiConfig {
        MppiConfig {
            horizon: 3,
            iterations: 6,
            samples: 512,
            elites: 64,
            policy_samples: 24,
            temperature: 0.5,
            min_std: 0.05,
            max_std: 2.0,
            discount: 0.99,
        }
    }

    /// Parses a TOML table (every field required, unknown fields rejected) and validates
    /// it; `origin` names the source in error messages.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<MppiConfig, PlanError> {
        let config: MppiConfig = toml::from_str(text).map_err(|e| PlanError::ConfigToml {
            origin: origin.to_owned(),
            source: Box::new(e),
        })?;
        config.validate()?;
        Ok(config)
    }

    /// Number of Gaussian candidates per iteration (`samples − policy_samples`).
    pub fn gaussian_samples(&self) -> usize {
        self.samples.saturating_sub(self.policy_samples)
    }

    /// Checks every range; the planner refuses a configuration that fails.
    pub fn validate(&self) -> Result<(), PlanError> {
        let invalid =
            |field: &'static str, reason: String| Err(PlanError::InvalidConfig { field, reason });
        if self.horizon == 0 {
            return invalid("horizon", "must be at least 1".into());
        }
        if self.iterations == 0 {
            return invalid("iterations", "must be at least 1".into());
        }
        if self.samples == 0 {
            return invalid("samples", "must be at least 1".into());
        }
        if self.elites == 0 || self.elites > self.samples {
            return invalid(
                "elites",
                format!(
                    "must lie in 1..={} (samples), got {}",
                    self.samples, self.elites
                ),
            );
        }
        if self.policy_samples >= self.samples {
            return invalid(
                "policy_samples",
                format!(
                    "must be below samples ({}) so that the Gaussian search has candidates, got {}",
                    self.samples, self.policy_samples
                ),
            );
        }
        if !(self.temperature.is_finite() && self.temperature > 0.0) {
            return invalid(
                "temperature",
                format!("must be positive and finite, got {}", self.temperature),
            );
        }
        if !(self.min_std.is_finite() && self.min_std > 0.0) {
            return invalid(
                "min_std",
                format!("must be positive and finite, got {}", self.min_std),
            );
        }
        if !(self.max_std.is_finite() && self.max_std >= self.min_std) {
            return invalid(
                "max_std",
                format!(
                    "must be finite and at least min_std ({}), got {}",
                    self.min_std, self.max_std
                ),
            );
        }
        if !(self.discount > 0.0 && self.discount <= 1.0) {
            return invalid(
                "discount",
                format!("must lie in (0, 1], got {}", self.discount),
            );
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const REFERENCE_TOML: &str = "horizon = 3\niterations = 6\nsamples = 512\nelites = 64\n\
        policy_samples = 24\ntemperature = 0.5\nmin_std = 0.05\nmax_std = 2.0\ndiscount = 0.99\n";

    #[test]
    fn reference_matches_the_reference_config_and_validates() {
        let r = MppiConfig::reference();
        assert!(r.validate().is_ok());
        assert_eq!(
            (
                r.horizon,
                r.iterations,
                r.samples,
                r.elites,
                r.policy_samples
            ),
            (3, 6, 512, 64, 24)
        );
        assert_eq!(
            (r.temperature, r.min_std, r.max_std, r.discount),
            (0.5, 0.05, 2.0, 0.99)
        );
        assert_eq!(r.gaussian_samples(), 488);
        let parsed = MppiConfig::from_toml_str(REFERENCE_TOML, "ref.toml").unwrap();
        assert_eq!(parsed, r);
        let round = toml::to_string(&r).unwrap();
        assert_eq!(MppiConfig::from_toml_str(&round, "round trip").unwrap(), r);
    }

    #[test]
    fn unknown_and_missing_fields_are_rejected_with_their_position() {
        let extra = format!("{REFERENCE_TOML}momentum = 0.1\n");
        let err = MppiConfig::from_toml_str(&extra, "plan.toml").unwrap_err();
        let msg = err.to_string();
        assert!(msg.starts_with("plan.toml: "), "{msg}");
        assert!(msg.contains("momentum") && msg.contains("line 10"), "{msg}");
        let missing = REFERENCE_TOML.replace("elites = 64\n", "");
        let msg = MppiConfig::from_toml_str(&missing, "plan.toml")
            .unwrap_err()
            .to_string();
        assert!(msg.contains("elites"), "{msg}");
    }

    #[test]
    fn out_of_range_values_name_their_field() {
        type Edit = fn(&mut MppiConfig);
        let cases: [(&str, Edit); 10] = [
            ("horizon", |c| c.horizon = 0),
            ("iterations", |c| c.iterations = 0),
            ("samples", |c| c.samples = 0),
            ("elites", |c| c.elites = 513),
            ("elites", |c| c.elites = 0),
            ("policy_samples", |c| c.policy_samples = 512),
            ("temperature", |c| c.temperature = f32::NAN),
            ("min_std", |c| c.min_std = 0.0),
            ("max_std", |c| c.max_std = 0.01),
            ("discount", |c| c.discount = 1.5),
        ];
        for (field, edit) in cases {
            let mut c = MppiConfig::reference();
            edit(&mut c);
            match c.validate() {
                Err(PlanError::InvalidConfig { field: f, .. }) => assert_eq!(f, field),
                other => panic!("{field}: {other:?}"),
            }
        }
        // A validation failure also surfaces from the TOML path.
        let bad = REFERENCE_TOML.replace("discount = 0.99", "discount = 0.0");
        assert!(matches!(
            MppiConfig::from_toml_str(&bad, "x"),
            Err(PlanError::InvalidConfig {
                field: "discount",
                ..
            })
        ));
    }
}
