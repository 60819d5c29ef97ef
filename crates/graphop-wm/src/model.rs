//! `GraphOpWm`: the components of Sec. 4 assembled, with the transition of Algorithm 1.

use crate::basis::LocalBasis;
use crate::basis_norm::basis_norm;
use crate::config::{RolloutEdgeFeatures, WmConfig};
use crate::encoder::BodyEncoder;
use crate::error::{Result, input_err};
use crate::gates::{GatedCoefficients, StateGates};
use crate::graph_input::{DynamicEdges, DynamicInput, PackedTopology, StaticInput};
use crate::heads::Heads;
use crate::morphology_encoder::MorphologyEncoder;
use crate::normalization::Normalization;
use crate::operator::{StructuredOperator, graph_transition};
use crate::qr::orthonormal_modes;
use crate::readout::Readout;
use graphop_tensor::{Module, ParamId, ParamStore, Tape, Var};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The static side of Eq. (structured_operator) for a packed batch, after QR: `(d_m, w_m,
/// U_m, s_m)`. Computed once per morphology and reused across time steps and candidates.
#[derive(Clone, Copy, Debug)]
pub struct OperatorFactors {
    /// d_m (G·N × 1).
    pub d: Var,
    /// w_m (G·E × 1).
    pub w: Var,
    /// U_m = qr(Ũ_m) (G·N × r).
    pub u: Var,
    /// s_m (G × r).
    pub s: Var,
}

/// Everything one transition step produced.
#[derive(Clone, Copy, Debug)]
pub struct Transition {
    /// Ẑ_{t+1} (G·N × d), Eq. (graph_transition).
    pub z_next: Var,
    /// The normalized basis B̄_t (G·N × d), Eq. (basis_norm).
    pub b_bar: Var,
    /// The state-gated operator A_{m,t}.
    pub operator: StructuredOperator,
    /// The readout of Z_t, Eq. (global_readout).
    pub readout: Readout,
}

/// Tape storage reused across calls; a clone starts empty.
#[derive(Debug, Default)]
pub(crate) struct Scratch(pub(crate) graphop_tensor::Workspace);

impl Clone for Scratch {
    fn clone(&self) -> Self {
        Self::default()
    }
}

/// GraphOp-WM.
///
/// Every parameter lives in one [`ParamStore`] under the component's name (`encoder.*`,
/// `basis.*`, `morphology.*`, `gates.*`, `readout.*`, `edge_embedding.*`, `reward.*`,
/// `value.*`, `value_target.*`, `q{k}.*`, `policy.*`, `observation.*`, `decoder.*`, and the
/// untrained feature statistics `norm.*`).
#[derive(Clone, Debug)]
pub struct GraphOpWm {
    cfg: WmConfig,
    params: ParamStore,
    pub(crate) scratch: Scratch,
    /// E_φ.
    pub encoder: BodyEncoder,
    /// b_θ.
    pub basis: LocalBasis,
    /// G_ψ.
    pub morphology: MorphologyEncoder,
    /// g_d, g_e, g_s.
    pub gates: StateGates,
    /// Readout and heads.
    pub heads: Heads,
    /// Train-only feature statistics (`norm.*`, not trained).
    pub normalization: Normalization,
}

impl GraphOpWm {
    /// A freshly initialized model; every initial weight comes from `seed`. V̄ starts as a
    /// copy of V.
    pub fn new(cfg: WmConfig, seed: u64) -> Result<Self> {
        cfg.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut p = ParamStore::new();
        let encoder = BodyEncoder::new(&mut p, "encoder", &cfg, &mut rng)?;
        let basis = LocalBasis::new(&mut p, "basis", &cfg, &mut rng)?;
        let morphology = MorphologyEncoder::new(&mut p, "morphology", &cfg, &mut rng)?;
        let gates = StateGates::new(&mut p, "gates", &cfg, &mut rng)?;
        let heads = Heads::new(&mut p, &cfg, &mut rng)?;
        let d = &cfg.dims;
        let normalization = Normalization::new(
            &mut p,
            "norm",
            d.node_dynamic,
            d.node_static,
            d.edge_static,
            d.root_qpos,
            d.root_qvel,
        )?;
        Ok(Self {
            cfg,
            params: p,
            scratch: Scratch::default(),
            encoder,
            basis,
            morphology,
            gates,
            heads,
            normalization,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &WmConfig {
        &self.cfg
    }

    /// The parameter store (borrowed by tapes).
    pub fn params(&self) -> &ParamStore {
        &self.params
    }

    /// The parameter store, mutable (optimizer steps, checkpoint loads).
    pub fn params_mut(&mut self) -> &mut ParamStore {
        &mut self.params
    }

    /// Every trained parameter: all but the target V̄ and the normalization statistics.
    pub fn trained_params(&self) -> Vec<ParamId> {
        let mut fixed = self.heads.value_target.params();
        fixed.extend(self.normalization.params());
        self.params
            .ids()
            .into_iter()
            .filter(|id| !fixed.contains(id))
            .collect()
    }

    /// Soft update of the target value, `V̄ ← (1 − τ) V̄ + τ V`.
    pub fn update_target(&mut self, tau: f32) -> Result<()> {
        let (t, s) = (self.heads.value_target.params(), self.heads.value.params());
        Ok(self.params.polyak_update(&t, &s, tau)?)
    }

    /// Body tokens `Z = E_φ(x)`.
    pub fn encode_tokens(&self, tape: &mut Tape<'_>, x: &DynamicInput) -> Result<Var> {
        self.encoder.forward(tape, x)
    }

    /// `(d_m, w_m, U_m, s_m)`: G_ψ followed by the per-graph QR. Under the `blind_operator`
    /// ablation G_ψ reads constant (standardized zero, the training mean) attributes.
    pub fn operator_factors(
        &self,
        tape: &mut Tape<'_>,
        s: &StaticInput,
    ) -> Result<OperatorFactors> {
        let blind;
        let s = if self.cfg.ablation.blind_operator {
            let topo = *s.topology();
            let d = &self.cfg.dims;
            let nodes = tape.full(topo.node_rows(), d.node_static, 0.0);
            let edges = tape.full(topo.edge_rows(), d.edge_static, 0.0);
            blind = StaticInput::new(topo, nodes, edges, d.node_static, d.edge_static)?;
            &blind
        } else {
            s
        };
        let c = self.morphology.forward(tape, s)?;
        let u = orthonormal_modes(tape, c.u_tilde, s.topology())?;
        Ok(OperatorFactors {
            d: c.d,
            w: c.w,
            u,
            s: c.s,
        })
    }

    /// The normalized basis B̄ (Eq. local_basis, then Eq. basis_norm unless ablated). `leak`
    /// must be given exactly when the config enables `leak_static_into_basis`.
    pub fn basis_bar(
        &self,
        tape: &mut Tape<'_>,
        z: Var,
        x: &DynamicEdges,
        leak: Option<&StaticInput>,
    ) -> Result<Var> {
        let b = match (self.basis.is_leaky(), leak) {
            (false, None) => self.basis.forward(tape, z, x)?,
            (true, Some(s)) => self.basis.forward_leaky(tape, z, x, s)?,
            (false, Some(_)) => {
                return Err(input_err(
                    "basis_bar",
                    "static attributes given without the leak ablation",
                ));
            }
            (true, None) => {
                return Err(input_err(
                    "basis_bar",
                    "the leak ablation needs the static attributes",
                ));
            }
        };
        if self.cfg.ablation.no_basis_norm {
            Ok(b)
        } else {
            basis_norm(tape, b, x.topology(), self.cfg.basis_eps)
        }
    }

    /// The state-gated operator A_{m,t} for tokens `z` with readout `r`.
    pub fn gated_operator(
        &self,
        tape: &mut Tape<'_>,
        z: Var,
        x: &DynamicEdges,
        r: &Readout,
        f: &OperatorFactors,
    ) -> Result<StructuredOperator> {
        let c = GatedCoefficients {
            d: f.d,
            w: f.w,
            s: f.s,
        };
        let gated = self.gates.forward(tape, z, x, r.h_g, &c)?;
        let a = &self.cfg.ablation;
        let keep = !a.no_operator;
        Ok(StructuredOperator::new(gated, f.u).with_terms(
            keep,
            keep && !a.no_graph_term,
            keep && !a.no_low_rank,
        ))
    }

    /// One step of Algorithm 1: readout, basis, normalization, gates, operator and
    /// Eq. (graph_transition). `x` carries the edge features `[q, q̇, a_t]` of this step.
    pub fn transition(
        &self,
        tape: &mut Tape<'_>,
        z: Var,
        x: &DynamicEdges,
        f: &OperatorFactors,
        leak: Option<&StaticInput>,
    ) -> Result<Transition> {
        let topo = *x.topology();
        let readout = self.heads.readout.forward(tape, &topo, z)?;
        let b_bar = self.basis_bar(tape, z, x, leak)?;
        let operator = self.gated_operator(tape, z, x, &readout, f)?;
        let z_next = graph_transition(tape, &topo, z, &operator, b_bar)?;
        Ok(Transition {
            z_next,
            b_bar,
            operator,
            readout,
        })
    }

    /// The standardized joint state `[q, q̇]` (G·E × 2) decoded from tokens `z` (the
    /// observation decoder's joint columns mapped to the joint-state statistics), without
    /// gradient: the edge features of [`RolloutEdgeFeatures::Decoded`] rollouts.
    pub fn decoded_joint_state(
        &self,
        tape: &mut Tape<'_>,
        topo: &PackedTopology,
        z: Var,
    ) -> Result<Var> {
        let j = self.heads.decoder.joints(tape, topo, z)?;
        let map = self
            .normalization
            .observation_joint_to_joint_state(&self.params);
        let mut cols = Vec::with_capacity(2);
        for (c, (scale, offset)) in map.into_iter().enumerate() {
            let x = tape.slice_cols(j, c, 1)?;
            let x = tape.scale(x, scale)?;
            cols.push(tape.add_scalar(x, offset)?);
        }
        let js = tape.concat_cols(&cols)?;
        Ok(tape.stop_gradient(js)?)
    }

    /// The edge joint state of the latent step after `z`'s: the decoded one under
    /// [`RolloutEdgeFeatures::Decoded`], else `frozen` (the encoded observation's).
    pub fn rollout_joint_state(
        &self,
        tape: &mut Tape<'_>,
        topo: &PackedTopology,
        z_next: Var,
        frozen: Var,
    ) -> Result<Var> {
        match (self.cfg.rollout_edge_features, topo.dof) {
            (RolloutEdgeFeatures::Frozen, _) => Ok(frozen),
            (RolloutEdgeFeatures::Decoded, None) => self.decoded_joint_state(tape, topo, z_next),
            // A weld has no joint state to decode: it keeps the observed one (always 0).
            (RolloutEdgeFeatures::Decoded, Some((_, dof))) => {
                let decoded = self.decoded_joint_state(tape, topo, z_next)?;
                let moving = tape.mul(decoded, dof)?;
                let welded = tape.mul(frozen, dof)?;
                let welded = tape.sub(frozen, welded)?;
                Ok(tape.add(moving, welded)?)
            }
        }
    }

    /// The actuated edges' static attributes p_e (G·A × edge_static).
    pub fn actuator_attributes(&self, tape: &mut Tape<'_>, s: &StaticInput) -> Result<Var> {
        Ok(tape.gather_rows(s.edge_attributes(), s.topology().actuator_edge)?)
    }

    /// Checks that a packed topology has the body-type width this model was built for.
    pub fn check_topology(&self, topo: &PackedTopology) -> Result<()> {
        if topo.node_type.cols() != self.cfg.dims.body_types {
            return Err(input_err(
                "topology",
                format!(
                    "{} body types, the model has {}",
                    topo.node_type.cols(),
                    self.cfg.dims.body_types
                ),
            ));
        }
        Ok(())
    }
}
