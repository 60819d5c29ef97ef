//! Data-collection policies: uniform random actions, temporally correlated
//! (Ornstein–Uhlenbeck) noise, or any closure.

use crate::env::Observation;
use crate::error::SimError;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The ChaCha stream random policies draw from (stream 0 is the reset noise).
pub const POLICY_STREAM: u64 = 1;

/// Chooses normalized actions in `[-1, 1]`.
///
/// Random policies draw from `ChaCha8Rng::seed_from_u64(seed)` on stream 1 (the reset noise
/// uses stream 0 of the same seed), so one seed fixes a whole rollout.
pub trait Policy {
    /// Writes the action of step `t` (0-based) for the current observation into `action`.
    fn act(&mut self, t: usize, observation: &Observation, action: &mut [f64]);
}

impl<F: FnMut(usize, &Observation, &mut [f64])> Policy for F {
    fn act(&mut self, t: usize, observation: &Observation, action: &mut [f64]) {
        self(t, observation, action)
    }
}

/// Open-loop exploration noise (independent of the observation, so two morphologies can be
/// driven by the same sequence).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum NoiseSpec {
    /// Independent `U[-1, 1)` per component and step.
    Uniform,
    /// Discretized Ornstein–Uhlenbeck process per component, `x₀ ~ σ·N(0, 1)`,
    /// `x_{t+1} = ρ·x_t + σ·√(1 − ρ²)·ε_t` (stationary standard deviation `σ`, lag-one
    /// correlation `ρ`); the action is `x_t` clipped to `[-1, 1]`.
    OrnsteinUhlenbeck {
        /// Lag-one autocorrelation, in `[0, 1)`.
        rho: f64,
        /// Stationary standard deviation, positive.
        sigma: f64,
    },
    /// Not noise: the closed-loop planner of [`Planner`](crate::Planner) through the variant's own
    /// simulator (a behaviour policy that locomotes). Rollouts under it plan on the first
    /// variant; a paired second variant replays the first one's actions.
    Planner(crate::planner::PlannerSpec),
}

impl NoiseSpec {
    /// Checks the parameters.
    pub fn validate(&self) -> Result<(), SimError> {
        if let NoiseSpec::Planner(spec) = self {
            return spec.validate();
        }
        if let NoiseSpec::OrnsteinUhlenbeck { rho, sigma } = *self {
            if !(0.0..1.0).contains(&rho) {
                return Err(SimError::InvalidConfig {
                    field: "rho",
                    reason: format!("must lie in [0, 1), got {rho}"),
                });
            }
            if !(sigma > 0.0 && sigma.is_finite()) {
                return Err(SimError::InvalidConfig {
                    field: "sigma",
                    reason: format!("must be positive and finite, got {sigma}"),
                });
            }
        }
        Ok(())
    }
}

/// A seeded noise policy ([`NoiseSpec`]).
#[derive(Clone, Debug)]
pub struct NoisePolicy {
    spec: NoiseSpec,
    rng: ChaCha8Rng,
    state: Vec<f64>,
    started: bool,
}

impl NoisePolicy {
    /// A policy for `action_dim` actuators whose randomness comes from `seed` (stream
    /// [`POLICY_STREAM`]).
    pub fn new(spec: NoiseSpec, action_dim: usize, seed: u64) -> Result<NoisePolicy, SimError> {
        spec.validate()?;
        if let NoiseSpec::Planner(_) = spec {
            return Err(SimError::InvalidConfig {
                field: "policy",
                reason: "the planner is closed-loop: it has no open-loop action sequence".into(),
            });
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(POLICY_STREAM);
        Ok(NoisePolicy {
            spec,
            rng,
            state: vec![0.0; action_dim],
            started: false,
        })
    }

    /// Draws the next action into `action` (length `action_dim`).
    pub fn next_action(&mut self, action: &mut [f64]) {
        match self.spec {
            NoiseSpec::Uniform => {
                for a in action.iter_mut() {
                    *a = self.rng.random_range(-1.0..1.0);
                }
            }
            NoiseSpec::OrnsteinUhlenbeck { rho, sigma } => {
                let innovation = sigma * (1.0 - rho * rho).sqrt();
                for x in self.state.iter_mut() {
                    let e: f64 = self.rng.sample(rand_distr::StandardNormal);
                    *x = if self.started {
                        rho * *x + innovation * e
                    } else {
                        sigma * e
                    };
                }
                self.started = true;
                for (a, x) in action.iter_mut().zip(&self.state) {
                    *a = x.clamp(-1.0, 1.0);
                }
            }
            // `new` refuses the planner, so no NoisePolicy holds one.
            NoiseSpec::Planner(_) => action.fill(0.0),
        }
    }

    /// The first `steps` actions, row-major (`steps × action_dim`).
    pub fn sequence(&mut self, steps: usize) -> Vec<f64> {
        let dim = self.state.len();
        let mut out = vec![0.0; steps * dim];
        for row in out.chunks_exact_mut(dim.max(1)).take(steps) {
            self.next_action(row);
        }
        out
    }
}

impl Policy for NoisePolicy {
    fn act(&mut self, _t: usize, _observation: &Observation, action: &mut [f64]) {
        self.next_action(action);
    }
}

/// Replays a fixed action sequence (row-major `steps × action_dim`); past its end it
/// repeats zeros.
#[derive(Clone, Debug)]
pub struct ReplayPolicy {
    actions: Vec<f64>,
    action_dim: usize,
}

impl ReplayPolicy {
    /// Replays `actions`, `action_dim` numbers per step.
    pub fn new(actions: Vec<f64>, action_dim: usize) -> ReplayPolicy {
        ReplayPolicy {
            actions,
            action_dim,
        }
    }
}

impl Policy for ReplayPolicy {
    fn act(&mut self, t: usize, _observation: &Observation, action: &mut [f64]) {
        let start = t * self.action_dim;
        match self.actions.get(start..start + self.action_dim) {
            Some(row) => action.copy_from_slice(row),
            None => action.fill(0.0),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn empty_obs() -> Observation {
        Observation {
            vector: vec![],
            nodes: vec![],
            edges: vec![],
        }
    }

    #[test]
    fn uniform_noise_is_seeded_and_in_range() {
        let a = NoisePolicy::new(NoiseSpec::Uniform, 3, 9)
            .unwrap()
            .sequence(100);
        let b = NoisePolicy::new(NoiseSpec::Uniform, 3, 9)
            .unwrap()
            .sequence(100);
        let c = NoisePolicy::new(NoiseSpec::Uniform, 3, 10)
            .unwrap()
            .sequence(100);
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert!(a.iter().all(|x| (-1.0..1.0).contains(x)));
        let mean = a.iter().sum::<f64>() / a.len() as f64;
        assert!(mean.abs() < 0.1);
    }

    #[test]
    fn ou_noise_is_correlated_with_the_requested_scale() {
        let spec = NoiseSpec::OrnsteinUhlenbeck {
            rho: 0.9,
            sigma: 0.3,
        };
        let seq = NoisePolicy::new(spec, 1, 4).unwrap().sequence(20_000);
        let n = seq.len() as f64;
        let mean = seq.iter().sum::<f64>() / n;
        let var = seq.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
        let lag1 = seq
            .windows(2)
            .map(|w| (w[0] - mean) * (w[1] - mean))
            .sum::<f64>()
            / (n - 1.0)
            / var;
        // Clipping at ±1 is rare at σ = 0.3 (3.3σ), so the moments are those of the process.
        assert!((var.sqrt() - 0.3).abs() < 0.03, "std {}", var.sqrt());
        assert!((lag1 - 0.9).abs() < 0.02, "lag-1 correlation {lag1}");
        assert!(seq.iter().all(|x| (-1.0..=1.0).contains(x)));
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]
        #[test]
        fn noise_actions_stay_in_range_and_replay_per_seed(
            rho in 0.0f64..0.999,
            sigma in 0.01f64..10.0,
            seed in proptest::prelude::any::<u64>(),
            dim in 1usize..8,
        ) {
            for spec in [NoiseSpec::Uniform, NoiseSpec::OrnsteinUhlenbeck { rho, sigma }] {
                let a = NoisePolicy::new(spec, dim, seed).unwrap().sequence(50);
                proptest::prop_assert_eq!(a.len(), 50 * dim);
                proptest::prop_assert!(a.iter().all(|x| (-1.0..=1.0).contains(x)));
                let b = NoisePolicy::new(spec, dim, seed).unwrap().sequence(50);
                proptest::prop_assert_eq!(a, b);
            }
        }
    }

    #[test]
    fn invalid_parameters_are_rejected() {
        let bad = NoiseSpec::OrnsteinUhlenbeck {
            rho: 1.0,
            sigma: 0.3,
        };
        assert!(matches!(
            NoisePolicy::new(bad, 2, 0),
            Err(SimError::InvalidConfig { field: "rho", .. })
        ));
        let bad = NoiseSpec::OrnsteinUhlenbeck {
            rho: 0.5,
            sigma: f64::NAN,
        };
        assert!(NoisePolicy::new(bad, 2, 0).is_err());
    }

    #[test]
    fn closures_and_replays_are_policies() {
        let mut calls = 0;
        let mut p = |t: usize, _o: &Observation, a: &mut [f64]| {
            calls += 1;
            a.fill(t as f64 * 0.1);
        };
        let mut a = [0.0; 2];
        p.act(3, &empty_obs(), &mut a);
        assert_eq!(a, [0.30000000000000004; 2]);
        assert_eq!(calls, 1);
        let mut r = ReplayPolicy::new(vec![1.0, 2.0, 3.0, 4.0], 2);
        r.act(1, &empty_obs(), &mut a);
        assert_eq!(a, [3.0, 4.0]);
        r.act(2, &empty_obs(), &mut a);
        assert_eq!(a, [0.0, 0.0]);
    }
}
