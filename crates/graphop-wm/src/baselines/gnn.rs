//! The `gnn` baseline: an interaction-network-style message-passing world model over the
//! same graph, with static attributes as ordinary node and edge inputs and a plain residual
//! update instead of the structured operator.
//!
//! Encoder `z_i = SimNorm(MLP[x^v_i, p^v_i, mean incident x^e, type_i])`; each step runs
//! `message_rounds` rounds of `m_e = MLP_e[h_i, h_j, x^e_e, p^e_e]`,
//! `h_i ← h_i + MLP_v[h_i, Σ_{e∋i} m_e, p^v_i]` from `h = Z_t`, and `Ẑ_{t+1} = h`. The readout
//! and every head are GraphOp-WM's ([`Heads`]), and so are the losses, without L_pair and
//! L_op.

use crate::config::WmConfig;
use crate::error::{Result, input_err};
use crate::graph_input::{PackedTopology, StaticInput, edge_features_with_actions};
use crate::heads::Heads;
use crate::loss::{
    GraphRollout, LossOptions, LossOutput, TrainingBatch, TrainingPairs, combine, head_losses,
    td_targets,
};
use crate::model::Scratch;
use crate::nn::{Mlp, ParamMode};
use crate::normalization::Normalization;
use crate::trainer::Trainable;
use crate::world_model::{
    Latent, MorphologyBatch, MorphologyContext, ObservationBatch, PolicyOutput, WorldModel,
};
use graphop_tensor::{Module, ParamId, ParamStore, Tape, Tensor, Var};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The `gnn` world model.
#[derive(Clone, Debug)]
pub struct GnnWm {
    cfg: WmConfig,
    params: ParamStore,
    scratch: Scratch,
    encoder: Mlp,
    edge_mlps: Vec<Mlp>,
    node_mlps: Vec<Mlp>,
    /// Readout and heads (as in GraphOp-WM).
    pub heads: Heads,
    /// Train-only feature statistics (`norm.*`, not trained).
    pub normalization: Normalization,
}

/// A packed batch on a tape: topology, static attributes, actuated edges' attributes.
struct Bound {
    topo: PackedTopology,
    statics: StaticInput,
    p_act: Var,
}

impl GnnWm {
    /// A freshly initialized model from `seed` (sizes from `cfg`: d, hidden, rounds, dims).
    pub fn new(cfg: WmConfig, seed: u64) -> Result<Self> {
        cfg.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut p = ParamStore::new();
        let (d, h, s, dims) = (cfg.latent_dim, cfg.hidden_dim, cfg.init_std, &cfg.dims);
        let encoder = Mlp::new(
            &mut p,
            "encoder",
            dims.node_dynamic + dims.node_static + dims.edge_dynamic + dims.body_types,
            &[h],
            d,
            s,
            &mut rng,
        )?;
        let rounds = cfg.message_rounds.max(1);
        let mut edge_mlps = Vec::with_capacity(rounds);
        let mut node_mlps = Vec::with_capacity(rounds);
        for k in 0..rounds {
            edge_mlps.push(Mlp::new(
                &mut p,
                &format!("dynamics.edge{k}"),
                2 * d + dims.edge_dynamic + dims.edge_static,
                &[h],
                d,
                s,
                &mut rng,
            )?);
            node_mlps.push(Mlp::new(
                &mut p,
                &format!("dynamics.node{k}"),
                2 * d + dims.node_static,
                &[h],
                d,
                s,
                &mut rng,
            )?);
        }
        let heads = Heads::new(&mut p, &cfg, &mut rng)?;
        let normalization = Normalization::new(
            &mut p,
            "norm",
            dims.node_dynamic,
            dims.node_static,
            dims.edge_static,
            dims.root_qpos,
            dims.root_qvel,
        )?;
        Ok(Self {
            cfg,
            params: p,
            scratch: Scratch::default(),
            encoder,
            edge_mlps,
            node_mlps,
            heads,
            normalization,
        })
    }

    fn bind(&self, tape: &mut Tape<'_>, m: &MorphologyBatch) -> Result<Bound> {
        let dims = &self.cfg.dims;
        let topo = PackedTopology::register(tape, m.family(), m.graphs(), dims.body_types)?;
        let np = tape.constant(m.node_attributes());
        let ep = tape.constant(m.edge_attributes());
        let statics = StaticInput::new(topo, np, ep, dims.node_static, dims.edge_static)?;
        let p_act = tape.gather_rows(ep, topo.actuator_edge)?;
        Ok(Bound {
            topo,
            statics,
            p_act,
        })
    }

    /// Body tokens from node features `nx` and joint state `js` (a = 0, as at decision time).
    fn encode_var(
        &self,
        tape: &mut Tape<'_>,
        b: &Bound,
        nx: Var,
        js: Var,
        mode: ParamMode,
    ) -> Result<Var> {
        let zero = tape.full(b.topo.actuator_rows(), 1, 0.0);
        let ex = edge_features_with_actions(tape, &b.topo, js, zero)?;
        let both = tape.concat_rows(&[ex, ex])?;
        let agg = tape.segment_mean(both, b.topo.incident)?;
        let inp = tape.concat_cols(&[nx, b.statics.node_attributes(), agg, b.topo.node_type])?;
        let h = self.encoder.forward_mode(tape, inp, mode)?;
        Ok(tape.simnorm(h, self.cfg.simnorm_group)?)
    }

    /// One step of residual message passing under edge features `ex` = [q, q̇, a].
    fn step_var(&self, tape: &mut Tape<'_>, b: &Bound, z: Var, ex: Var) -> Result<Var> {
        let topo = &b.topo;
        let mut h = z;
        for (em, nm) in self.edge_mlps.iter().zip(&self.node_mlps) {
            let e_in = tape.gather_concat_cols(&[
                (h, Some(topo.edge_parent)),
                (h, Some(topo.edge_child)),
                (ex, None),
                (b.statics.edge_attributes(), None),
            ])?;
            let m = em.forward(tape, e_in)?;
            let both = tape.concat_rows(&[m, m])?;
            let agg = tape.segment_sum(both, topo.incident)?;
            let n_in = tape.concat_cols(&[h, agg, b.statics.node_attributes()])?;
            let dh = nm.forward(tape, n_in)?;
            h = tape.add(h, dh)?;
        }
        Ok(h)
    }

    /// The objective (Eq. total_loss without L_pair and L_op).
    pub fn total_loss(
        &self,
        tape: &mut Tape<'_>,
        batch: &TrainingBatch,
        opts: &LossOptions,
    ) -> Result<LossOutput> {
        let normalized = self.normalization.training_batch(&self.params, batch)?;
        let batch = &normalized;
        let inc_scale = self
            .normalization
            .increment_scale(&self.params, batch.observations[0].cols())?;
        let w = &self.cfg.loss;
        let h = batch.horizon();
        let b = self.bind(tape, &batch.morphology)?;
        let mut z_tar = Vec::with_capacity(h);
        for k in 1..=h {
            let (nx, js) = (
                tape.constant(&batch.node_features[k]),
                tape.constant(&batch.joint_state[k]),
            );
            z_tar.push(self.encode_var(tape, &b, nx, js, ParamMode::Detached)?);
        }
        let y = td_targets(&self.heads, w.gamma, tape, &b.topo, batch, &z_tar)?;
        let (nx, js0) = (
            tape.constant(&batch.node_features[0]),
            tape.constant(&batch.joint_state[0]),
        );
        let mut z = self.encode_var(tape, &b, nx, js0, ParamMode::Train)?;
        let mut roll = GraphRollout {
            latents: vec![z],
            readouts: Vec::with_capacity(h),
        };
        let mut l_dyn: Option<Var> = None;
        let mut rho = 1.0f32;
        for (k, &zt) in z_tar.iter().enumerate() {
            roll.readouts
                .push(self.heads.readout.forward(tape, &b.topo, z)?.g);
            let a = tape.constant(&batch.actions[k]);
            let ex = edge_features_with_actions(tape, &b.topo, js0, a)?;
            z = self.step_var(tape, &b, z, ex)?;
            let d = tape.sub(z, zt)?;
            let sq = tape.square(d)?;
            let s = tape.sum(sq)?;
            let ld = tape.scale(s, rho / z.rows() as f32)?;
            l_dyn = Some(match l_dyn {
                Some(t) => tape.add(t, ld)?,
                None => ld,
            });
            roll.latents.push(z);
            rho *= w.rho;
        }
        let heads = head_losses(
            &self.heads,
            w,
            tape,
            &b.topo,
            batch,
            b.p_act,
            &roll,
            &y,
            opts,
            &inc_scale,
        )?;
        combine(
            tape,
            w,
            l_dyn.expect("horizon ≥ 1"),
            heads,
            (None, 0.0),
            None,
        )
    }

    fn no_grad<T>(&mut self, f: impl FnOnce(&Self, &mut Tape<'_>) -> Result<T>) -> Result<T> {
        let mut ws = std::mem::take(&mut self.scratch.0);
        let out = {
            let mut tape = Tape::no_grad(&self.params, &mut ws);
            f(self, &mut tape)
        };
        self.scratch.0 = ws;
        out
    }

    fn check(ctx: &MorphologyContext, z: &Latent, actions: Option<&Tensor>) -> Result<()> {
        if z.graphs != ctx.graphs() {
            return Err(input_err(
                "latent",
                format!("{} graphs for a context of {}", z.graphs, ctx.graphs()),
            ));
        }
        let a = ctx.morphology().family().n_actuators();
        if let Some(t) = actions
            && t.shape() != (z.graphs, a)
        {
            return Err(input_err(
                "actions",
                format!(
                    "expected [{} x {a}], got [{} x {}]",
                    z.graphs,
                    t.rows(),
                    t.cols()
                ),
            ));
        }
        Ok(())
    }

    /// The inputs of the action-conditioned heads (reward and Q): bound batch, tokens,
    /// readout `g`, actuator-edge embedding `z_e` and the actions as a column.
    fn action_heads_input(
        &self,
        tape: &mut Tape<'_>,
        ctx: &MorphologyContext,
        z: &Latent,
        actions: &Tensor,
    ) -> Result<(Bound, Var, Var, Var, Var)> {
        let (b, zv, _) = self.bind_latent(tape, ctx, z)?;
        let a = tape.constant_from(actions.len(), 1, actions.data())?;
        let g = self.heads.readout.forward(tape, &b.topo, zv)?.g;
        let ze = self
            .heads
            .edge_embedding
            .forward(tape, &b.topo, zv, b.p_act, ParamMode::Train)?;
        Ok((b, zv, g, ze, a))
    }

    /// Binds a context and a latent; returns (bound batch, tokens, joint state).
    fn bind_latent(
        &self,
        tape: &mut Tape<'_>,
        ctx: &MorphologyContext,
        z: &Latent,
    ) -> Result<(Bound, Var, Var)> {
        let b = self.bind(tape, ctx.morphology())?;
        let zv = tape.constant(&z.tokens);
        let js = tape.constant(&z.joint_state);
        Ok((b, zv, js))
    }
}

impl Trainable for GnnWm {
    fn params(&self) -> &ParamStore {
        &self.params
    }
    fn params_mut(&mut self) -> &mut ParamStore {
        &mut self.params
    }
    fn trained_params(&self) -> Vec<ParamId> {
        let mut t = self.heads.value_target.params();
        t.extend(self.normalization.params());
        self.params
            .ids()
            .into_iter()
            .filter(|id| !t.contains(id))
            .collect()
    }
    fn update_target(&mut self, tau: f32) -> Result<()> {
        let (t, s) = (self.heads.value_target.params(), self.heads.value.params());
        Ok(self.params.polyak_update(&t, &s, tau)?)
    }
    fn loss(
        &self,
        tape: &mut Tape<'_>,
        batch: &TrainingBatch,
        _pairs: Option<&TrainingPairs>,
        opts: &LossOptions,
    ) -> Result<LossOutput> {
        self.total_loss(tape, batch, opts)
    }
    fn config_json(&self) -> String {
        serde_json::to_string(&self.cfg).expect("config serializes")
    }
    fn fit_normalization(&mut self, batches: &[graphop_morph::SegmentBatch]) -> Result<()> {
        self.normalization.fit(&mut self.params, batches)
    }
}

impl WorldModel for GnnWm {
    fn name(&self) -> &str {
        "gnn"
    }

    fn num_parameters(&self) -> usize {
        self.trained_params()
            .iter()
            .map(|&id| self.params.get(id).len())
            .sum()
    }

    fn prepare(&mut self, morphology: &MorphologyBatch) -> Result<MorphologyContext> {
        let m = self.normalization.morphology(&self.params, morphology)?;
        Ok(MorphologyContext::new(m, Vec::new()))
    }

    fn encode(&mut self, ctx: &MorphologyContext, obs: &ObservationBatch) -> Result<Latent> {
        let obs = &self.normalization.observation_batch(&self.params, obs)?;
        let tokens = self.no_grad(|m, tape| {
            let b = m.bind(tape, ctx.morphology())?;
            let (nx, js) = (
                tape.constant(&obs.node_features),
                tape.constant(&obs.joint_state),
            );
            let z = m.encode_var(tape, &b, nx, js, ParamMode::Train)?;
            Ok(tape.to_tensor(z))
        })?;
        Ok(Latent {
            graphs: ctx.graphs(),
            tokens,
            joint_state: obs.joint_state.clone(),
        })
    }

    fn next(&mut self, ctx: &MorphologyContext, z: &Latent, actions: &Tensor) -> Result<Latent> {
        Self::check(ctx, z, Some(actions))?;
        let tokens = self.no_grad(|m, tape| {
            let (b, zv, js) = m.bind_latent(tape, ctx, z)?;
            let a = tape.constant_from(actions.len(), 1, actions.data())?;
            let ex = edge_features_with_actions(tape, &b.topo, js, a)?;
            let n = m.step_var(tape, &b, zv, ex)?;
            Ok(tape.to_tensor(n))
        })?;
        Ok(Latent {
            tokens,
            ..z.clone()
        })
    }

    fn reward(&mut self, ctx: &MorphologyContext, z: &Latent, actions: &Tensor) -> Result<Tensor> {
        Self::check(ctx, z, Some(actions))?;
        self.no_grad(|m, tape| {
            let (b, zv, g, ze, a) = m.action_heads_input(tape, ctx, z, actions)?;
            let rew = m.heads.reward.forward(tape, &b.topo, g, zv, ze, a)?;
            Ok(tape.to_tensor(rew))
        })
    }

    fn value(&mut self, ctx: &MorphologyContext, z: &Latent) -> Result<Tensor> {
        Self::check(ctx, z, None)?;
        self.no_grad(|m, tape| {
            let (b, zv, _) = m.bind_latent(tape, ctx, z)?;
            let r = m.heads.readout.forward(tape, &b.topo, zv)?;
            let out = m.heads.value.forward(tape, r.g, ParamMode::Train)?;
            Ok(tape.to_tensor(out))
        })
    }

    fn target_value(&mut self, ctx: &MorphologyContext, z: &Latent) -> Result<Tensor> {
        Self::check(ctx, z, None)?;
        self.no_grad(|m, tape| {
            let (b, zv, _) = m.bind_latent(tape, ctx, z)?;
            let r = m.heads.readout.forward(tape, &b.topo, zv)?;
            let out = m.heads.value_target.forward(tape, r.g, ParamMode::Train)?;
            Ok(tape.to_tensor(out))
        })
    }

    fn q(&mut self, ctx: &MorphologyContext, z: &Latent, actions: &Tensor) -> Result<Tensor> {
        Self::check(ctx, z, Some(actions))?;
        self.no_grad(|m, tape| {
            let (b, _, g, ze, a) = m.action_heads_input(tape, ctx, z, actions)?;
            let qs = m
                .heads
                .q
                .iter()
                .map(|q| q.forward(tape, &b.topo, g, ze, a, ParamMode::Train))
                .collect::<Result<Vec<_>>>()?;
            let all = tape.concat_cols(&qs)?;
            Ok(tape.to_tensor(all))
        })
    }

    fn policy(&mut self, ctx: &MorphologyContext, z: &Latent) -> Result<PolicyOutput> {
        Self::check(ctx, z, None)?;
        self.no_grad(|m, tape| {
            let (b, zv, _) = m.bind_latent(tape, ctx, z)?;
            let r = m.heads.readout.forward(tape, &b.topo, zv)?;
            let p = m.heads.policy.forward(tape, &b.topo, zv, b.p_act, r.g)?;
            let (g, a) = (z.graphs, b.topo.actuators);
            Ok(PolicyOutput {
                mean: Tensor::from_slice(g, a, tape.value(p.mean))?,
                log_std: Tensor::from_slice(g, a, tape.value(p.log_std))?,
            })
        })
    }

    fn decode(&mut self, ctx: &MorphologyContext, z: &Latent) -> Result<Tensor> {
        Self::check(ctx, z, None)?;
        let out = self.no_grad(|m, tape| {
            let (b, zv, _) = m.bind_latent(tape, ctx, z)?;
            let out = m.heads.decoder.forward(tape, &b.topo, zv)?;
            Ok(tape.to_tensor(out))
        })?;
        self.normalization
            .denormalize_observations(&self.params, &out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::{training_batch, uniform};
    use graphop_tensor::{Adam, AdamConfig, Gradients, Workspace};

    #[test]
    fn one_backward_reaches_every_parameter() {
        let cfg = WmConfig::tiny();
        let mut m = GnnWm::new(cfg.clone(), 1).unwrap();
        for (k, id) in m.params.ids().into_iter().enumerate() {
            let (r, c) = m.params.get(id).shape();
            *m.params.get_mut(id) = uniform(r, c, 300 + k as u64);
        }
        let b = training_batch(&cfg, 3, 3, 2);
        let mut grads = Gradients::new(&m.params);
        let mut ws = Workspace::new();
        let mut tape = Tape::new(&m.params, &mut ws);
        let out = m
            .total_loss(&mut tape, &b, &LossOptions::default())
            .unwrap();
        assert_eq!((out.terms.pair, out.terms.op), (0.0, 0.0));
        tape.backward(out.total, &mut grads).unwrap();
        drop(tape);
        for id in m.trained_params() {
            assert!(
                grads.get(id).data().iter().any(|&v| v != 0.0),
                "no gradient reached `{}`",
                m.params.name(id)
            );
        }
    }

    #[test]
    fn static_attributes_reach_the_gnn_dynamics_and_adam_lowers_its_loss() {
        let cfg = WmConfig::tiny();
        let mut m = GnnWm::new(cfg.clone(), 2).unwrap();
        let b = training_batch(&cfg, 6, 3, 7);
        let obs = ObservationBatch {
            node_features: b.node_features[0].clone(),
            joint_state: b.joint_state[0].clone(),
            flat: None,
        };
        let g = b.graphs();
        let other = MorphologyBatch::new(
            b.morphology.family().clone(),
            g,
            uniform(g * 4, cfg.dims.node_static, 91),
            uniform(g * 3, cfg.dims.edge_static, 92),
        )
        .unwrap();
        let (c1, c2) = (
            m.prepare(&b.morphology).unwrap(),
            m.prepare(&other).unwrap(),
        );
        let z = m.encode(&c1, &obs).unwrap();
        let act = uniform(g, 3, 5);
        assert_ne!(
            m.next(&c1, &z, &act).unwrap(),
            m.next(&c2, &z, &act).unwrap()
        );
        assert_eq!(m.decode(&c1, &z).unwrap().shape(), (g, 11));
        let ids = m.trained_params();
        let mut opt = Adam::new(AdamConfig::adam(3e-3), &m.params, ids).unwrap();
        let mut grads = Gradients::new(&m.params);
        let mut ws = Workspace::new();
        let (mut first, mut last) = (None, 0.0);
        for step in 0..40 {
            grads.zero();
            {
                let mut tape = Tape::new(&m.params, &mut ws);
                let opts = LossOptions {
                    q_scale: 1.0,
                    noise_seed: step,
                    first_segment: 0,
                };
                let out = m.total_loss(&mut tape, &b, &opts).unwrap();
                last = out.terms.total - cfg.loss.policy * out.terms.policy;
                first.get_or_insert(last);
                tape.backward(out.total, &mut grads).unwrap();
            }
            opt.step(&mut m.params, &grads).unwrap();
        }
        assert!(last < 0.7 * first.unwrap(), "{first:?} -> {last}");
    }
}
