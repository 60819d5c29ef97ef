//! `WmConfig`: sizes, ablation switches and loss weights of GraphOp-WM.

use crate::error::{Result, WmError};
use serde::{Deserialize, Serialize};

/// Widths of the per-node and per-edge feature vectors the model reads, as fixed by the
/// morphology graph's feature schema (Sec. 4.1).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FeatureDims {
    /// Dynamic node features x^v (14: position relative to root, quaternion, linear and
    /// angular velocity, contact).
    pub node_dynamic: usize,
    /// Dynamic joint-edge features x^e = [q, q̇, a] (3).
    pub edge_dynamic: usize,
    /// Static node attributes p^v (12).
    pub node_static: usize,
    /// Static joint-edge attributes p^e (12).
    pub edge_static: usize,
    /// Number of body types (one-hot `type_i`).
    pub body_types: usize,
    /// Root generalized coordinates in the gymnasium observation, without the x position
    /// (2 for the planar robots: z and pitch).
    pub root_qpos: usize,
    /// Root generalized velocities in the gymnasium observation (3: ẋ, ż, pitch rate).
    pub root_qvel: usize,
}

impl FeatureDims {
    /// The widths of graphop-morph's feature schema (`NODE_DYNAMIC_DIM`, `EDGE_DYNAMIC_DIM`,
    /// `NODE_STATIC_DIM`, `EDGE_STATIC_DIM`) for a family with `body_types` body types and the
    /// planar root (2 positions without x, 3 velocities).
    pub fn morph_schema(body_types: usize) -> Self {
        Self {
            node_dynamic: graphop_morph::NODE_DYNAMIC_DIM,
            edge_dynamic: graphop_morph::EDGE_DYNAMIC_DIM,
            node_static: graphop_morph::NODE_STATIC_DIM,
            edge_static: graphop_morph::EDGE_STATIC_DIM,
            body_types,
            root_qpos: 2,
            root_qvel: 3,
        }
    }
}

/// Ablation switches (Sec. 4.5 and the benchmark's ablations).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Ablation {
    /// Drop `U Diag(s) Uᵀ` from Eq. (structured_operator).
    pub no_low_rank: bool,
    /// Drop `E Diag(w) Eᵀ` from Eq. (structured_operator).
    pub no_graph_term: bool,
    /// Use the raw basis `B` instead of Eq. (basis_norm).
    pub no_basis_norm: bool,
    /// Set the weight of Eq. (pair_loss) to zero.
    pub no_paired_loss: bool,
    /// Negative control: concatenate the static node attributes to the input of the local
    /// basis, breaking information separation on purpose.
    pub leak_static_into_basis: bool,
    /// `A ≡ I` in Eq. (graph_transition): the transition is the basis alone, `Ẑ = Z + B̄`.
    pub no_operator: bool,
    /// The morphology encoder G_ψ receives constant static attributes (the training mean),
    /// so the operator keeps its structure and gates but cannot see the morphology.
    pub blind_operator: bool,
    /// The body encoder's output without SimNorm (the paper does not prescribe it).
    pub encoder_no_simnorm: bool,
}

/// The joint state `[q, q̇]` the basis and gates read on the edges at latent steps after the
/// first (Eq. local_basis reads `[q_t, q̇_t, a_t]` at every step t).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RolloutEdgeFeatures {
    /// The encoded observation's `[q_0, q̇_0]` at every step (the reference workload's form).
    #[default]
    Frozen,
    /// `[q_t, q̇_t]` decoded from Ẑ_t by the observation decoder at every step (without
    /// gradient through the decoded values).
    Decoded,
}

/// Weights of Eq. (total_loss) and the TD settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LossWeights {
    /// Temporal weight ρ of the multi-step dynamics loss (`ρ^{h−1}`).
    pub rho: f32,
    /// Discount γ of the TD target.
    pub gamma: f32,
    /// Weight of L_dyn (latent consistency).
    pub dynamics: f32,
    /// Weight of the observation anchor (observation head on every latent of the rollout).
    pub observation: f32,
    /// Weight of the decoder loss (gymnasium observation layout): the increment term
    /// `D(Ẑ_{t+h}) − D(Z_t)` against `o_{t+h} − o_t` plus `decode_absolute` times the
    /// absolute term on every latent.
    pub decode: f32,
    /// Relative weight of the absolute decoder term `D(Ẑ_{t+h})` against `o_{t+h}`.
    #[serde(default = "default_decode_absolute")]
    pub decode_absolute: f32,
    /// λ_r.
    pub reward: f32,
    /// λ_V.
    pub value: f32,
    /// λ_Q.
    pub q: f32,
    /// λ_pair.
    pub pair: f32,
    /// λ_op.
    pub op: f32,
    /// λ_d inside L_op.
    pub op_d: f32,
    /// λ_w inside L_op.
    pub op_w: f32,
    /// λ_s inside L_op.
    pub op_s: f32,
    /// Weight of the policy loss.
    pub policy: f32,
    /// Entropy coefficient α of the policy loss (TD-MPC2: 1e-4).
    pub entropy: f32,
}

impl LossWeights {
    /// `ρ` and `γ` in `[0, 1]`; every weight non-negative and finite.
    pub fn validate(&self) -> Result<()> {
        let l = self;
        let unit = [("loss.rho", l.rho), ("loss.gamma", l.gamma)];
        for (f, v) in unit {
            if !(0.0..=1.0).contains(&v) {
                return Err(WmError::Config {
                    field: f.into(),
                    reason: format!("must lie in [0, 1], got {v}"),
                });
            }
        }
        let weights = [
            ("loss.dynamics", l.dynamics),
            ("loss.observation", l.observation),
            ("loss.decode", l.decode),
            ("loss.decode_absolute", l.decode_absolute),
            ("loss.reward", l.reward),
            ("loss.value", l.value),
            ("loss.q", l.q),
            ("loss.pair", l.pair),
            ("loss.op", l.op),
            ("loss.op_d", l.op_d),
            ("loss.op_w", l.op_w),
            ("loss.op_s", l.op_s),
            ("loss.policy", l.policy),
            ("loss.entropy", l.entropy),
        ];
        for (f, v) in weights {
            if !(v >= 0.0 && v.is_finite()) {
                return Err(WmError::Config {
                    field: f.into(),
                    reason: format!("must be non-negative and finite, got {v}"),
                });
            }
        }
        Ok(())
    }
}

fn default_decode_absolute() -> f32 {
    0.1
}

impl Default for LossWeights {
    fn default() -> Self {
        Self {
            rho: 0.5,
            gamma: 0.99,
            dynamics: 1.0,
            observation: 1.0,
            decode: 1.0,
            decode_absolute: default_decode_absolute(),
            reward: 0.5,
            value: 0.1,
            q: 0.1,
            pair: 1.0,
            op: 1.0,
            op_d: 1e-3,
            op_w: 1e-3,
            op_s: 1e-3,
            policy: 1.0,
            entropy: 1e-4,
        }
    }
}

/// The complete configuration of a GraphOp-WM model.
///
/// [`WmConfig::reference`] is the `ref` configuration of `docs/reference-workload.md` (Hopper graphs);
/// [`WmConfig::tiny`] is a small preset for tests. Configs read from TOML reject unknown
/// fields and are range-checked by [`WmConfig::validate`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WmConfig {
    /// Latent channels d of every body token.
    pub latent_dim: usize,
    /// Hidden width of encoder, basis, reward-global, value, Q and policy MLPs.
    pub hidden_dim: usize,
    /// Width of the morphology encoder G_ψ (node, edge and message MLPs).
    pub morph_dim: usize,
    /// Hidden width of gates, node / actuator reward terms and observation head.
    pub small_hidden_dim: usize,
    /// Rank r of the nonlocal modes.
    pub rank: usize,
    /// SimNorm group size of the encoder output.
    pub simnorm_group: usize,
    /// Message-passing rounds of G_ψ.
    pub message_rounds: usize,
    /// Members of the Q ensemble.
    pub q_ensemble: usize,
    /// ε of Eq. (basis_norm).
    pub basis_eps: f32,
    /// Lower bound of the policy's log standard deviation.
    pub log_std_min: f32,
    /// Upper bound of the policy's log standard deviation.
    pub log_std_max: f32,
    /// Standard deviation of the truncated-normal weight initializer.
    pub init_std: f32,
    /// Input widths fixed by the feature schema.
    pub dims: FeatureDims,
    /// Ablation switches.
    #[serde(default)]
    pub ablation: Ablation,
    /// Edge joint state of latent rollouts.
    #[serde(default)]
    pub rollout_edge_features: RolloutEdgeFeatures,
    /// Loss weights.
    #[serde(default)]
    pub loss: LossWeights,
}

impl WmConfig {
    /// The `ref` configuration of `docs/reference-workload.md` on Hopper graphs: d = 64, hidden 128,
    /// r = 2, SimNorm groups of 8, G_ψ width 64 with 2 rounds, gates / small heads 64, Q
    /// ensemble of 2.
    pub fn reference() -> Self {
        Self {
            latent_dim: 64,
            hidden_dim: 128,
            morph_dim: 64,
            small_hidden_dim: 64,
            rank: 2,
            simnorm_group: 8,
            message_rounds: 2,
            q_ensemble: 2,
            basis_eps: 1e-6,
            log_std_min: -10.0,
            log_std_max: 2.0,
            init_std: 0.02,
            dims: FeatureDims {
                node_dynamic: 14,
                edge_dynamic: 3,
                node_static: 12,
                edge_static: 12,
                body_types: 4,
                root_qpos: 2,
                root_qvel: 3,
            },
            ablation: Ablation::default(),
            rollout_edge_features: RolloutEdgeFeatures::Frozen,
            loss: LossWeights::default(),
        }
    }

    /// The `ref` sizes on graphop-morph's feature schema (the widths real datasets have).
    pub fn reference_on_schema(body_types: usize) -> Self {
        Self {
            dims: FeatureDims::morph_schema(body_types),
            ..Self::reference()
        }
    }

    /// A small preset for unit tests: d = 8, hidden 16, G_ψ width 8, r = 2.
    pub fn tiny() -> Self {
        Self {
            latent_dim: 8,
            hidden_dim: 16,
            morph_dim: 8,
            small_hidden_dim: 8,
            simnorm_group: 4,
            // A larger initializer than TD-MPC2's so that tiny models have visible outputs.
            init_std: 0.3,
            ..Self::reference()
        }
    }

    /// Parses a TOML config (unknown fields are errors) and validates it; `origin` names the
    /// file in error messages.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self> {
        let cfg: Self = toml::from_str(text).map_err(|e| WmError::ConfigParse {
            origin: origin.to_string(),
            source: Box::new(e),
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Serializes to TOML.
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).expect("a WmConfig always serializes")
    }

    /// Range checks of every field.
    pub fn validate(&self) -> Result<()> {
        self.validate_sizes()?;
        if !(self.basis_eps > 0.0 && self.basis_eps.is_finite()) {
            return Err(WmError::Config {
                field: "basis_eps".into(),
                reason: format!("must be positive and finite, got {}", self.basis_eps),
            });
        }
        if self.log_std_min.is_nan()
            || self.log_std_max.is_nan()
            || self.log_std_min >= self.log_std_max
        {
            return Err(WmError::Config {
                field: "log_std_min".into(),
                reason: format!(
                    "must be below log_std_max, got [{}, {}]",
                    self.log_std_min, self.log_std_max
                ),
            });
        }
        if !(self.init_std > 0.0 && self.init_std.is_finite()) {
            return Err(WmError::Config {
                field: "init_std".into(),
                reason: format!("must be positive and finite, got {}", self.init_std),
            });
        }
        self.loss.validate()
    }

    /// Every size at least 1, the SimNorm group dividing the latent, edge features `[q, q̇, a]`.
    fn validate_sizes(&self) -> Result<()> {
        fn positive(field: &str, v: usize) -> Result<()> {
            if v == 0 {
                return Err(WmError::Config {
                    field: field.into(),
                    reason: "must be at least 1".into(),
                });
            }
            Ok(())
        }
        for (f, v) in [
            ("latent_dim", self.latent_dim),
            ("hidden_dim", self.hidden_dim),
            ("morph_dim", self.morph_dim),
            ("small_hidden_dim", self.small_hidden_dim),
            ("rank", self.rank),
            ("simnorm_group", self.simnorm_group),
            ("q_ensemble", self.q_ensemble),
            ("dims.node_dynamic", self.dims.node_dynamic),
            ("dims.node_static", self.dims.node_static),
            ("dims.edge_static", self.dims.edge_static),
            ("dims.body_types", self.dims.body_types),
        ] {
            positive(f, v)?;
        }
        if !self.latent_dim.is_multiple_of(self.simnorm_group) {
            return Err(WmError::Config {
                field: "simnorm_group".into(),
                reason: format!(
                    "{} does not divide latent_dim {}",
                    self.simnorm_group, self.latent_dim
                ),
            });
        }
        if self.dims.edge_dynamic != 3 {
            return Err(WmError::Config {
                field: "dims.edge_dynamic".into(),
                reason: format!(
                    "joint-edge features are [q, q̇, a] (3), got {}",
                    self.dims.edge_dynamic
                ),
            });
        }
        Ok(())
    }

    /// Width of the gymnasium observation the decoders produce for a graph with `joints`
    /// joint edges: `root_qpos + joints` positions, then `root_qvel + joints` velocities.
    pub fn observation_dim(&self, joints: usize) -> usize {
        self.dims.root_qpos + self.dims.root_qvel + 2 * joints
    }

    /// The weight of Eq. (pair_loss) after the `no_paired_loss` switch.
    pub fn pair_weight(&self) -> f32 {
        if self.ablation.no_paired_loss {
            0.0
        } else {
            self.loss.pair
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reference_matches_reference_config() {
        let c = WmConfig::reference();
        c.validate().unwrap();
        assert_eq!(
            (c.latent_dim, c.hidden_dim, c.rank, c.simnorm_group),
            (64, 128, 2, 8)
        );
        assert_eq!((c.morph_dim, c.message_rounds, c.q_ensemble), (64, 2, 2));
        assert_eq!(
            (
                c.dims.node_dynamic,
                c.dims.edge_dynamic,
                c.dims.node_static,
                c.dims.edge_static
            ),
            (14, 3, 12, 12)
        );
        assert_eq!(
            c.observation_dim(3),
            11,
            "Hopper's gymnasium observation has 11 entries"
        );
        WmConfig::tiny().validate().unwrap();
    }

    #[test]
    fn toml_round_trip_and_unknown_fields() {
        let c = WmConfig::tiny();
        let text = c.to_toml_string();
        assert_eq!(WmConfig::from_toml_str(&text, "t.toml").unwrap(), c);
        let bad = format!("{text}\nsurprise = 1\n");
        let err = WmConfig::from_toml_str(&bad, "t.toml")
            .unwrap_err()
            .to_string();
        assert!(
            err.starts_with("config t.toml:") && err.contains("surprise"),
            "{err}"
        );
    }

    #[test]
    fn validation_names_the_field() {
        let mut c = WmConfig::reference();
        c.simnorm_group = 7;
        assert_eq!(
            c.validate().unwrap_err().to_string(),
            "config field `simnorm_group`: 7 does not divide latent_dim 64"
        );
        let mut c = WmConfig::reference();
        c.loss.rho = 1.5;
        assert!(c.validate().unwrap_err().to_string().contains("`loss.rho`"));
        let mut c = WmConfig::reference();
        c.rank = 0;
        assert!(c.validate().unwrap_err().to_string().contains("`rank`"));
    }
}
