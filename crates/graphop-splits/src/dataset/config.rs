//! The collection configuration: segment sizes, the policy mix and its validation.

use super::*;

/// One exploration policy of the collection mix.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ExplorationPolicy {
    /// Independent uniform actions in `[-1, 1)`.
    Uniform,
    /// Temporally correlated Ornstein–Uhlenbeck noise of stationary std `sigma` and lag-one
    /// correlation `rho`, clipped to `[-1, 1]`.
    OrnsteinUhlenbeck {
        /// Lag-one autocorrelation in `[0, 1)`.
        rho: f64,
        /// Stationary standard deviation.
        sigma: f64,
    },
    /// The behaviour policy that locomotes: random-shooting MPC through the variant's own
    /// simulator (graphop-sim's `planner`), `samples` candidates of `horizon` steps,
    /// perturbation std `sigma`, exploration noise std `action_sigma` on the executed action.
    /// Paired segments replay the first variant's planned actions on the second.
    Planner {
        /// Candidate sequences per step.
        samples: usize,
        /// Steps each candidate is simulated.
        horizon: usize,
        /// Std of the candidates' perturbations.
        sigma: f64,
        /// Std of the exploration noise on the executed action.
        action_sigma: f64,
    },
}

impl ExplorationPolicy {
    /// The graphop-sim noise (or planner) of this policy.
    pub fn noise(self) -> NoiseSpec {
        match self {
            ExplorationPolicy::Uniform => NoiseSpec::Uniform,
            ExplorationPolicy::OrnsteinUhlenbeck { rho, sigma } => {
                NoiseSpec::OrnsteinUhlenbeck { rho, sigma }
            }
            ExplorationPolicy::Planner {
                samples,
                horizon,
                sigma,
                action_sigma,
            } => NoiseSpec::Planner(graphop_sim::PlannerSpec {
                samples,
                horizon,
                sigma,
                action_sigma,
            }),
        }
    }
}

/// How datasets are collected (sizes come from the benchmark profile).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CollectionConfig {
    /// Segments per variant.
    pub segments_per_variant: usize,
    /// Steps (transitions) per segment; each segment has `segment_length + 1` states.
    pub segment_length: usize,
    /// The policy mix: segment `i` uses `policies[i % policies.len()]` (repeat an entry to
    /// weight it).
    pub policies: Vec<ExplorationPolicy>,
    /// Pairs of training variants (per training split) that get paired segments, drawn
    /// without repeats: every distinct pair when absent, none at 0.
    #[serde(default)]
    pub paired_pairs: Option<usize>,
    /// Paired segments per pair. Each starts at a state of the first variant's own segments
    /// and at its aligned counterpart on the second (the paper's aligned pose).
    pub paired_segments_per_pair: usize,
    /// Steps of each paired segment (the transitions from the aligned start that the paired
    /// loss uses).
    #[serde(default = "default_paired_segment_length")]
    pub paired_segment_length: usize,
    /// Seed of every random choice of the collection.
    pub seed: u64,
}

pub(super) fn default_paired_segment_length() -> usize {
    1
}

impl CollectionConfig {
    /// A config with the default policy mix: uniform, and OU noise (ρ = 0.9) at σ = 0.25,
    /// 0.5 and 1.0.
    pub fn new(
        segments_per_variant: usize,
        segment_length: usize,
        paired_pairs: usize,
        paired_segments_per_pair: usize,
        seed: u64,
    ) -> CollectionConfig {
        let ou = |sigma| ExplorationPolicy::OrnsteinUhlenbeck { rho: 0.9, sigma };
        CollectionConfig {
            segments_per_variant,
            segment_length,
            policies: vec![ExplorationPolicy::Uniform, ou(0.25), ou(0.5), ou(1.0)],
            paired_pairs: Some(paired_pairs),
            paired_segments_per_pair,
            paired_segment_length: default_paired_segment_length(),
            seed,
        }
    }

    /// Parses a TOML config and validates it.
    pub fn from_toml(text: &str, origin: &str) -> Result<CollectionConfig, SplitsError> {
        let config: CollectionConfig =
            toml::from_str(text).map_err(|e| SplitsError::CollectionConfig {
                field: "(file)",
                message: format!("{origin}: {e}"),
            })?;
        config.validate()?;
        Ok(config)
    }

    /// Checks the ranges.
    pub fn validate(&self) -> Result<(), SplitsError> {
        let fail = |field, message: &str| {
            Err(SplitsError::CollectionConfig {
                field,
                message: message.to_string(),
            })
        };
        if self.segments_per_variant == 0 {
            return fail("segments_per_variant", "must be at least 1");
        }
        if self.segment_length == 0 {
            return fail("segment_length", "must be at least 1");
        }
        if self.policies.is_empty() {
            return fail("policies", "must list at least one policy");
        }
        for p in &self.policies {
            if let Err(e) = p.noise().validate() {
                return fail("policies", &e.to_string());
            }
        }
        if self.paired_pairs != Some(0) && self.paired_segments_per_pair == 0 {
            return fail(
                "paired_segments_per_pair",
                "must be at least 1 when pairs are asked",
            );
        }
        if self.paired_segment_length == 0 || self.paired_segment_length > self.segment_length {
            return fail(
                "paired_segment_length",
                "must be at least 1 and at most segment_length",
            );
        }
        Ok(())
    }

    /// The environment of every collected segment: gymnasium's without termination or a
    /// time limit, and without Ant's contact forces in the observation (the models decode
    /// root and joint coordinates only).
    pub(super) fn env_config() -> EnvConfig {
        EnvConfig {
            terminate_when_unhealthy: false,
            reset_noise: true,
            max_episode_steps: None,
            features: true,
            contact_forces_in_observation: false,
        }
    }
}
