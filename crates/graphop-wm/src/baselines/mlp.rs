//! The `mlp` and `mlp-context` baselines: a TD-MPC2-style MLP world model on the flat
//! gymnasium observation.
//!
//! Encoder `z = SimNorm(h(o))`, dynamics `z' = SimNorm(d([z, a]))` (TD-MPC2 predicts the next
//! latent directly), reward `R([z, a])`, value `V(z)` with a Polyak target `V̄`, a Q ensemble
//! `Q([z, a])`, a Gaussian policy `π(z)` with TD-MPC2's squashing, and a decoder to the
//! gymnasium observation (the common scoring space). `mlp-context` concatenates the flat
//! vector of the graph's static attributes (all node attributes, then all joint-edge
//! attributes) to the input of every network: morphology "as conditioning information".
//! Losses are those of Eq. (total_loss) that apply to a flat model: latent consistency with
//! ρ, decoder anchor, reward, TD value with V̄, Q, and the policy loss.

use crate::config::LossWeights;
use crate::error::{Result, WmError, input_err};
use crate::loss::{LossOptions, LossOutput, LossTerms, TrainingBatch, TrainingPairs};
use crate::loss::{decoder_loss, policy_noise};
use crate::nn::{Mlp, ParamMode};
use crate::normalization::Normalization;
use crate::trainer::Trainable;
use crate::world_model::{
    Latent, MorphologyBatch, MorphologyContext, ObservationBatch, PolicyOutput, WorldModel,
};
use graphop_tensor::{Module, ParamId, ParamStore, Tape, Tensor, Var, Workspace};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Sizes of the MLP baselines.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MlpWmConfig {
    /// Latent width (a multiple of `simnorm_group`).
    pub latent_dim: usize,
    /// Hidden width of every MLP.
    pub hidden_dim: usize,
    /// SimNorm group size.
    pub simnorm_group: usize,
    /// Q ensemble members.
    pub q_ensemble: usize,
    /// Gymnasium observation width.
    pub obs_dim: usize,
    /// Action width (actuators of the family).
    pub action_dim: usize,
    /// Width of the static-attribute context (0 for `mlp`, > 0 for `mlp-context`).
    pub context_dim: usize,
    /// Policy log-std bounds.
    pub log_std_min: f32,
    /// Policy log-std bounds.
    pub log_std_max: f32,
    /// Truncated-normal init std.
    pub init_std: f32,
    /// Loss weights (the graph-only terms are unused).
    #[serde(default)]
    pub loss: LossWeights,
    /// The root columns of the gymnasium observation, `[qpos without the horizontal
    /// position, qvel]`; `None`: the planar xz root `[2, 3]` (set with
    /// [`MlpWmConfig::with_root`], which keeps `None` for it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub root: Option<[usize; 2]>,
}

/// The planar xz root's observation columns: z and pitch, then ẋ, ż and the pitch rate.
const PLANAR_ROOT: [usize; 2] = [2, 3];

impl MlpWmConfig {
    /// TD-MPC2-shaped networks (2 hidden layers, 2 Q members) sized to GraphOp-WM's
    /// parameter budget at `ref` (latent 128, hidden 128: about 0.25–0.3 M parameters against
    /// GraphOp-WM's 0.28 M); `context_dim` 0 gives `mlp`, the flat static-attribute width
    /// gives `mlp-context`.
    pub fn for_family(obs_dim: usize, action_dim: usize, context_dim: usize) -> Self {
        Self {
            latent_dim: 128,
            hidden_dim: 128,
            simnorm_group: 8,
            q_ensemble: 2,
            obs_dim,
            action_dim,
            context_dim,
            log_std_min: -10.0,
            log_std_max: 2.0,
            init_std: 0.02,
            loss: LossWeights::default(),
            root: None,
        }
    }

    /// The config for a family whose observation has `root_qpos` + `root_qvel` root columns.
    pub fn with_root(self, root_qpos: usize, root_qvel: usize) -> Self {
        let root = [root_qpos, root_qvel];
        Self {
            root: (root != PLANAR_ROOT).then_some(root),
            ..self
        }
    }

    /// The root columns of the observation, `[qpos, qvel]`.
    pub fn root_columns(&self) -> [usize; 2] {
        self.root.unwrap_or(PLANAR_ROOT)
    }

    /// Range checks.
    pub fn validate(&self) -> Result<()> {
        let bad = |f: &str, r: String| WmError::Config {
            field: format!("mlp.{f}"),
            reason: r,
        };
        for (f, v) in [
            ("latent_dim", self.latent_dim),
            ("hidden_dim", self.hidden_dim),
            ("simnorm_group", self.simnorm_group),
            ("q_ensemble", self.q_ensemble),
            ("obs_dim", self.obs_dim),
            ("action_dim", self.action_dim),
        ] {
            if v == 0 {
                return Err(bad(f, "must be at least 1".into()));
            }
        }
        if !self.latent_dim.is_multiple_of(self.simnorm_group) {
            return Err(bad(
                "simnorm_group",
                format!(
                    "{} does not divide latent_dim {}",
                    self.simnorm_group, self.latent_dim
                ),
            ));
        }
        Ok(())
    }
}

/// The `mlp` / `mlp-context` world model.
#[derive(Debug)]
pub struct MlpWm {
    cfg: MlpWmConfig,
    params: ParamStore,
    encoder: Mlp,
    dynamics: Mlp,
    reward: Mlp,
    value: Mlp,
    value_target: Mlp,
    q: Vec<Mlp>,
    policy: Mlp,
    decoder: Mlp,
    /// Train-only feature statistics (`norm.*`, not trained).
    pub normalization: Normalization,
    ws: Workspace,
}

impl MlpWm {
    /// A freshly initialized model from `seed`.
    pub fn new(cfg: MlpWmConfig, seed: u64) -> Result<Self> {
        cfg.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut p = ParamStore::new();
        let (d, h, a, c, s) = (
            cfg.latent_dim,
            cfg.hidden_dim,
            cfg.action_dim,
            cfg.context_dim,
            cfg.init_std,
        );
        let encoder = Mlp::new(&mut p, "encoder", cfg.obs_dim + c, &[h], d, s, &mut rng)?;
        let dynamics = Mlp::new(&mut p, "dynamics", d + a + c, &[h, h], d, s, &mut rng)?;
        let reward = Mlp::new_zero_out(&mut p, "reward", d + a + c, &[h, h], 1, s, &mut rng)?;
        let value = Mlp::new_zero_out(&mut p, "value", d + c, &[h, h], 1, s, &mut rng)?;
        let value_target =
            Mlp::new_zero_out(&mut p, "value_target", d + c, &[h, h], 1, s, &mut rng)?;
        let q = (0..cfg.q_ensemble)
            .map(|k| {
                Mlp::new_zero_out(&mut p, &format!("q{k}"), d + a + c, &[h, h], 1, s, &mut rng)
            })
            .collect::<Result<Vec<_>>>()?;
        let policy = Mlp::new(&mut p, "policy", d + c, &[h, h], 2 * a, s, &mut rng)?;
        let decoder = Mlp::new(&mut p, "decoder", d, &[h], cfg.obs_dim, s, &mut rng)?;
        p.copy_values(&value_target.params(), &value.params())?;
        let [root_qpos, root_qvel] = cfg.root_columns();
        let normalization = Normalization::new(
            &mut p,
            "norm",
            graphop_morph::NODE_DYNAMIC_DIM,
            graphop_morph::NODE_STATIC_DIM,
            graphop_morph::EDGE_STATIC_DIM,
            root_qpos,
            root_qvel,
        )?;
        Ok(Self {
            cfg,
            params: p,
            encoder,
            dynamics,
            reward,
            value,
            value_target,
            q,
            policy,
            decoder,
            normalization,
            ws: Workspace::new(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &MlpWmConfig {
        &self.cfg
    }

    /// `[x, context]` for `mlp-context`, `x` for `mlp`.
    fn with_ctx(&self, tape: &mut Tape<'_>, x: Var, ctx: Option<Var>) -> Result<Var> {
        Ok(match ctx {
            Some(c) => tape.concat_cols(&[x, c])?,
            None => x,
        })
    }

    /// The flat context (G × context_dim) of a morphology batch with standardized
    /// attributes, `None` for `mlp`.
    fn context_tensor(&self, m: &MorphologyBatch) -> Result<Option<Tensor>> {
        if self.cfg.context_dim == 0 {
            return Ok(None);
        }
        let g = m.graphs();
        let (nv, ne) = (m.node_attributes().len() / g, m.edge_attributes().len() / g);
        if nv + ne != self.cfg.context_dim {
            return Err(input_err(
                "mlp-context",
                format!(
                    "static attributes give {} context columns, the model has {}",
                    nv + ne,
                    self.cfg.context_dim
                ),
            ));
        }
        let mut data = Vec::with_capacity(g * (nv + ne));
        for k in 0..g {
            data.extend_from_slice(&m.node_attributes().data()[k * nv..(k + 1) * nv]);
            data.extend_from_slice(&m.edge_attributes().data()[k * ne..(k + 1) * ne]);
        }
        Ok(Some(Tensor::from_vec(g, nv + ne, data)?))
    }

    fn encode_var(
        &self,
        tape: &mut Tape<'_>,
        obs: Var,
        ctx: Option<Var>,
        mode: ParamMode,
    ) -> Result<Var> {
        let x = self.with_ctx(tape, obs, ctx)?;
        let h = self.encoder.forward_mode(tape, x, mode)?;
        Ok(tape.simnorm(h, self.cfg.simnorm_group)?)
    }

    fn next_var(&self, tape: &mut Tape<'_>, z: Var, a: Var, ctx: Option<Var>) -> Result<Var> {
        let za = tape.concat_cols(&[z, a])?;
        let x = self.with_ctx(tape, za, ctx)?;
        let h = self.dynamics.forward(tape, x)?;
        Ok(tape.simnorm(h, self.cfg.simnorm_group)?)
    }

    fn za(&self, tape: &mut Tape<'_>, z: Var, a: Var, ctx: Option<Var>) -> Result<Var> {
        let za = tape.concat_cols(&[z, a])?;
        self.with_ctx(tape, za, ctx)
    }

    /// Pre-tanh (μ, log σ), each G × A.
    fn policy_var(&self, tape: &mut Tape<'_>, z: Var, ctx: Option<Var>) -> Result<(Var, Var)> {
        let x = self.with_ctx(tape, z, ctx)?;
        let out = self.policy.forward(tape, x)?;
        let a = self.cfg.action_dim;
        let mean = tape.slice_cols(out, 0, a)?;
        let raw = tape.slice_cols(out, a, a)?;
        let t = tape.tanh(raw)?;
        let t = tape.add_scalar(t, 1.0)?;
        let t = tape.scale(t, 0.5 * (self.cfg.log_std_max - self.cfg.log_std_min))?;
        Ok((mean, tape.add_scalar(t, self.cfg.log_std_min)?))
    }

    fn flat_obs(b: &TrainingBatch, k: usize) -> &Tensor {
        &b.observations[k]
    }

    fn actions_rows(b: &TrainingBatch, k: usize, a: usize) -> Result<Tensor> {
        Ok(Tensor::from_slice(b.graphs(), a, b.actions[k].data())?)
    }

    /// The objective on a gradient tape (see the module doc): the TD-MPC2 terms along the
    /// latent rollout, the decoder loss, and the policy loss on every latent.
    pub fn total_loss(
        &self,
        tape: &mut Tape<'_>,
        batch: &TrainingBatch,
        opts: &LossOptions,
    ) -> Result<LossOutput> {
        let batch = &self.normalized(batch)?;
        let inc_scale = self
            .normalization
            .increment_scale(&self.params, self.cfg.obs_dim)?;
        let ctx = self
            .context_tensor(&batch.morphology)?
            .map(|t| tape.constant(&t));
        let mut objective = Objective::default();
        let latents = self.rollout_losses(tape, batch, ctx, &mut objective)?;
        let decoded = latents
            .iter()
            .map(|&zk| self.decoder.forward(tape, zk))
            .collect::<Result<Vec<_>>>()?;
        let w = &self.cfg.loss;
        let lo = decoder_loss(tape, &decoded, batch, &inc_scale, w.decode_absolute)?;
        objective.terms.decode = tape.value(lo)[0];
        objective.add(tape, lo, w.decode)?;
        let policy_q_t0 = self.policy_losses(tape, batch, opts, ctx, &latents, &mut objective)?;
        let (total, terms) = objective.finish(tape)?;
        Ok(LossOutput {
            total,
            terms,
            policy_q_t0,
        })
    }

    /// The batch with its observations and static side standardized.
    fn normalized(&self, batch: &TrainingBatch) -> Result<TrainingBatch> {
        Ok(TrainingBatch {
            morphology: self.standardized_morphology(&batch.morphology)?,
            observations: batch
                .observations
                .iter()
                .map(|o| self.normalization.observations(&self.params, o))
                .collect::<Result<_>>()?,
            ..batch.clone()
        })
    }

    /// The latent rollout `z_{k+1} = f(z_k, a_k)` from the encoded `o_0`, adding for each step
    /// `k` (weighted by `ρ^k`) the reward, value and Q losses against the TD target
    /// `r_k + γ (1 − d_k) V̄(z̄_{k+1})` and the latent consistency `‖z_{k+1} − z̄_{k+1}‖²` to the
    /// detached target encoding. Returns `z_0 … z_H`.
    fn rollout_losses(
        &self,
        tape: &mut Tape<'_>,
        batch: &TrainingBatch,
        ctx: Option<Var>,
        objective: &mut Objective,
    ) -> Result<Vec<Var>> {
        let w = &self.cfg.loss;
        let (h, g, na) = (batch.horizon(), batch.graphs(), self.cfg.action_dim);
        let nodes = batch.morphology.family().n_nodes() as f32;
        let mut z_tar = Vec::with_capacity(h);
        for k in 1..=h {
            let o = tape.constant(Self::flat_obs(batch, k));
            z_tar.push(self.encode_var(tape, o, ctx, ParamMode::Detached)?);
        }
        let o0 = tape.constant(Self::flat_obs(batch, 0));
        let mut z = self.encode_var(tape, o0, ctx, ParamMode::Train)?;
        let mut latents = vec![z];
        let mut rho = 1.0f32;
        for (k, &zt) in z_tar.iter().enumerate() {
            let a = tape.constant(&Self::actions_rows(batch, k, na)?);
            let step = TdStep {
                rew: tape.constant(&batch.rewards[k]),
                done: tape.constant(&batch.terminated[k]),
                target: zt,
                rho,
                horizon: h,
            };
            self.td_losses(tape, z, a, ctx, &step, objective)?;
            z = self.next_var(tape, z, a, ctx)?;
            let d = tape.sub(z, zt)?;
            let sq = tape.square(d)?;
            let s = tape.sum(sq)?;
            let ld = tape.scale(s, 1.0 / (g as f32 * nodes))?;
            objective.terms.dynamics += rho * tape.value(ld)[0];
            objective.add(tape, ld, w.dynamics * rho)?;
            latents.push(z);
            rho *= w.rho;
        }
        Ok(latents)
    }

    /// The reward, value and Q losses of one rollout step from latent `z` and action `a`.
    fn td_losses(
        &self,
        tape: &mut Tape<'_>,
        z: Var,
        a: Var,
        ctx: Option<Var>,
        step: &TdStep,
        objective: &mut Objective,
    ) -> Result<()> {
        let w = &self.cfg.loss;
        // TD target with V̄ on the target encoding.
        let xv = self.with_ctx(tape, step.target, ctx)?;
        let vbar = self
            .value_target
            .forward_mode(tape, xv, ParamMode::Detached)?;
        let live = tape.scale(step.done, -w.gamma)?;
        let live = tape.add_scalar(live, w.gamma)?;
        let boot = tape.mul(live, vbar)?;
        let y = tape.add(step.rew, boot)?;
        let xza = self.za(tape, z, a, ctx)?;
        let r_hat = self.reward.forward(tape, xza)?;
        let lr = tape.mse(r_hat, step.rew)?;
        let (rho, h) = (step.rho, step.horizon);
        objective.terms.reward += rho * tape.value(lr)[0] / h as f32;
        objective.add(tape, lr, w.reward * rho / h as f32)?;
        let xz = self.with_ctx(tape, z, ctx)?;
        let v = self.value.forward(tape, xz)?;
        let lv = tape.mse(v, y)?;
        objective.terms.value += rho * tape.value(lv)[0] / h as f32;
        objective.add(tape, lv, w.value * rho / h as f32)?;
        for qm in &self.q {
            let qv = qm.forward(tape, xza)?;
            let lq = tape.mse(qv, y)?;
            let f = rho / (h * self.q.len()) as f32;
            objective.terms.q += f * tape.value(lq)[0];
            objective.add(tape, lq, w.q * f)?;
        }
        Ok(())
    }

    /// The policy loss on every (detached) latent, weighted by `ρ^k / (H + 1)`: entropy
    /// `α · |A| · log π(a|z)` minus `Q̄(z, a) / S` through detached Q parameters, with
    /// `a = tanh(μ + σ ε)`. Returns the mean Q at `k = 0` (for the running Q scale `S`).
    fn policy_losses(
        &self,
        tape: &mut Tape<'_>,
        batch: &TrainingBatch,
        opts: &LossOptions,
        ctx: Option<Var>,
        latents: &[Var],
        objective: &mut Objective,
    ) -> Result<Vec<f32>> {
        let w = &self.cfg.loss;
        let (h, g, na) = (batch.horizon(), batch.graphs(), self.cfg.action_dim);
        let mut rho = 1.0f32;
        let mut policy_q_t0 = Vec::new();
        for (k, &zk) in latents.iter().enumerate() {
            let zs = tape.stop_gradient(zk)?;
            let (mean, log_std) = self.policy_var(tape, zs, ctx)?;
            let eps = tape.constant(&policy_noise(opts, k, g, na));
            let sigma = tape.exp(log_std)?;
            let noise = tape.mul(eps, sigma)?;
            let u = tape.add(mean, noise)?;
            let a = tape.tanh(u)?;
            let e2 = tape.square(eps)?;
            let e2 = tape.scale(e2, -0.5)?;
            let lp = tape.sub(e2, log_std)?;
            let lp = tape.add_scalar(lp, -0.5 * (2.0 * std::f32::consts::PI).ln())?;
            let lp = tape.row_sum(lp)?;
            let xza = self.za(tape, zs, a, ctx)?;
            let mut qs = Vec::with_capacity(self.q.len());
            for qm in &self.q {
                qs.push(qm.forward_mode(tape, xza, ParamMode::Detached)?);
            }
            let qcat = tape.concat_cols(&qs)?;
            let q_avg = tape.row_mean(qcat)?;
            if k == 0 {
                policy_q_t0 = tape.value(q_avg).to_vec();
            }
            let ent = tape.scale(lp, w.entropy * na as f32)?;
            let qsc = tape.scale(q_avg, 1.0 / opts.q_scale.max(1e-6))?;
            let per = tape.sub(ent, qsc)?;
            let lpi = tape.mean(per)?;
            let f = rho / (h + 1) as f32;
            objective.terms.policy += f * tape.value(lpi)[0];
            objective.add(tape, lpi, w.policy * f)?;
            rho *= w.rho;
        }
        Ok(policy_q_t0)
    }

    /// The static side standardized (only `mlp-context` reads it; `mlp` keeps it as is).
    fn standardized_morphology(&self, m: &MorphologyBatch) -> Result<MorphologyBatch> {
        if self.cfg.context_dim == 0 {
            return Ok(m.clone());
        }
        self.normalization.morphology(&self.params, m)
    }

    fn no_grad<T>(&mut self, f: impl FnOnce(&Self, &mut Tape<'_>) -> Result<T>) -> Result<T> {
        let mut ws = std::mem::take(&mut self.ws);
        let out = {
            let mut tape = Tape::no_grad(&self.params, &mut ws);
            f(self, &mut tape)
        };
        self.ws = ws;
        out
    }

    fn bind_ctx(&self, tape: &mut Tape<'_>, ctx: &MorphologyContext) -> Option<Var> {
        ctx.cache().first().map(|t| tape.constant(t))
    }

    fn check(&self, ctx: &MorphologyContext, z: &Latent, actions: Option<&Tensor>) -> Result<()> {
        if z.graphs != ctx.graphs() || z.tokens.shape() != (z.graphs, self.cfg.latent_dim) {
            return Err(input_err(
                "latent",
                format!(
                    "{} graphs of shape {:?} for a context of {}",
                    z.graphs,
                    z.tokens.shape(),
                    ctx.graphs()
                ),
            ));
        }
        if let Some(a) = actions
            && a.shape() != (z.graphs, self.cfg.action_dim)
        {
            return Err(input_err(
                "actions",
                format!(
                    "expected [{} x {}], got [{} x {}]",
                    z.graphs,
                    self.cfg.action_dim,
                    a.rows(),
                    a.cols()
                ),
            ));
        }
        Ok(())
    }
}

impl Trainable for MlpWm {
    fn params(&self) -> &ParamStore {
        &self.params
    }
    fn params_mut(&mut self) -> &mut ParamStore {
        &mut self.params
    }
    fn trained_params(&self) -> Vec<ParamId> {
        let mut t = self.value_target.params();
        t.extend(self.normalization.params());
        self.params
            .ids()
            .into_iter()
            .filter(|id| !t.contains(id))
            .collect()
    }
    fn update_target(&mut self, tau: f32) -> Result<()> {
        let (t, s) = (self.value_target.params(), self.value.params());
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

impl WorldModel for MlpWm {
    fn name(&self) -> &str {
        if self.cfg.context_dim > 0 {
            "mlp-context"
        } else {
            "mlp"
        }
    }

    fn num_parameters(&self) -> usize {
        self.trained_params()
            .iter()
            .map(|&id| self.params.get(id).len())
            .sum()
    }

    fn prepare(&mut self, morphology: &MorphologyBatch) -> Result<MorphologyContext> {
        let m = self.standardized_morphology(morphology)?;
        let cache = self.context_tensor(&m)?.into_iter().collect();
        Ok(MorphologyContext::new(m, cache))
    }

    fn encode(&mut self, ctx: &MorphologyContext, obs: &ObservationBatch) -> Result<Latent> {
        let flat = obs.flat.as_ref().ok_or_else(|| {
            input_err(
                "observations",
                "the MLP baselines read the flat gymnasium observation",
            )
        })?;
        if flat.shape() != (ctx.graphs(), self.cfg.obs_dim) {
            return Err(input_err(
                "observations",
                format!(
                    "expected [{} x {}], got {:?}",
                    ctx.graphs(),
                    self.cfg.obs_dim,
                    flat.shape()
                ),
            ));
        }
        let flat = &self.normalization.observations(&self.params, flat)?;
        let tokens = self.no_grad(|m, tape| {
            let c = m.bind_ctx(tape, ctx);
            let o = tape.constant(flat);
            let z = m.encode_var(tape, o, c, ParamMode::Train)?;
            Ok(tape.to_tensor(z))
        })?;
        Ok(Latent {
            graphs: ctx.graphs(),
            tokens,
            joint_state: obs.joint_state.clone(),
        })
    }

    fn next(&mut self, ctx: &MorphologyContext, z: &Latent, actions: &Tensor) -> Result<Latent> {
        self.check(ctx, z, Some(actions))?;
        let tokens = self.no_grad(|m, tape| {
            let c = m.bind_ctx(tape, ctx);
            let (zv, a) = (tape.constant(&z.tokens), tape.constant(actions));
            let n = m.next_var(tape, zv, a, c)?;
            Ok(tape.to_tensor(n))
        })?;
        Ok(Latent {
            tokens,
            ..z.clone()
        })
    }

    fn reward(&mut self, ctx: &MorphologyContext, z: &Latent, actions: &Tensor) -> Result<Tensor> {
        self.check(ctx, z, Some(actions))?;
        self.no_grad(|m, tape| {
            let c = m.bind_ctx(tape, ctx);
            let (zv, a) = (tape.constant(&z.tokens), tape.constant(actions));
            let x = m.za(tape, zv, a, c)?;
            let r = m.reward.forward(tape, x)?;
            Ok(tape.to_tensor(r))
        })
    }

    fn value(&mut self, ctx: &MorphologyContext, z: &Latent) -> Result<Tensor> {
        self.check(ctx, z, None)?;
        self.no_grad(|m, tape| {
            let c = m.bind_ctx(tape, ctx);
            let zv = tape.constant(&z.tokens);
            let x = m.with_ctx(tape, zv, c)?;
            let v = m.value.forward(tape, x)?;
            Ok(tape.to_tensor(v))
        })
    }

    fn target_value(&mut self, ctx: &MorphologyContext, z: &Latent) -> Result<Tensor> {
        self.check(ctx, z, None)?;
        self.no_grad(|m, tape| {
            let c = m.bind_ctx(tape, ctx);
            let zv = tape.constant(&z.tokens);
            let x = m.with_ctx(tape, zv, c)?;
            let v = m.value_target.forward(tape, x)?;
            Ok(tape.to_tensor(v))
        })
    }

    fn q(&mut self, ctx: &MorphologyContext, z: &Latent, actions: &Tensor) -> Result<Tensor> {
        self.check(ctx, z, Some(actions))?;
        self.no_grad(|m, tape| {
            let c = m.bind_ctx(tape, ctx);
            let (zv, a) = (tape.constant(&z.tokens), tape.constant(actions));
            let x = m.za(tape, zv, a, c)?;
            let qs =
                m.q.iter()
                    .map(|q| q.forward(tape, x))
                    .collect::<Result<Vec<_>>>()?;
            let all = tape.concat_cols(&qs)?;
            Ok(tape.to_tensor(all))
        })
    }

    fn policy(&mut self, ctx: &MorphologyContext, z: &Latent) -> Result<PolicyOutput> {
        self.check(ctx, z, None)?;
        self.no_grad(|m, tape| {
            let c = m.bind_ctx(tape, ctx);
            let zv = tape.constant(&z.tokens);
            let (mean, log_std) = m.policy_var(tape, zv, c)?;
            Ok(PolicyOutput {
                mean: tape.to_tensor(mean),
                log_std: tape.to_tensor(log_std),
            })
        })
    }

    fn decode(&mut self, ctx: &MorphologyContext, z: &Latent) -> Result<Tensor> {
        self.check(ctx, z, None)?;
        let o = self.no_grad(|m, tape| {
            let zv = tape.constant(&z.tokens);
            let o = m.decoder.forward(tape, zv)?;
            Ok(tape.to_tensor(o))
        })?;
        self.normalization
            .denormalize_observations(&self.params, &o)
    }
}

/// The tape inputs of one TD step: reward, termination, the detached target latent
/// `z̄_{k+1}`; its terms are weighted by `ρ^k / H`.
struct TdStep {
    rew: Var,
    done: Var,
    target: Var,
    rho: f32,
    horizon: usize,
}

/// The weighted sum of the loss terms on the tape, and each term's value for the log.
#[derive(Default)]
struct Objective {
    total: Option<Var>,
    terms: LossTerms,
}

impl Objective {
    /// Adds `weight · x` to the total.
    fn add(&mut self, tape: &mut Tape<'_>, x: Var, weight: f32) -> Result<()> {
        let wx = tape.scale(x, weight)?;
        self.total = Some(match self.total {
            Some(t) => tape.add(t, wx)?,
            None => wx,
        });
        Ok(())
    }

    /// The total and the logged terms; an error if no term was added.
    fn finish(self, tape: &Tape<'_>) -> Result<(Var, LossTerms)> {
        let total = self
            .total
            .ok_or_else(|| input_err("batch", "the objective has no term (horizon 0)"))?;
        let terms = LossTerms {
            total: tape.value(total)[0],
            ..self.terms
        };
        Ok((total, terms))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::{SyntheticSource, uniform};
    use crate::trainer::{TrainConfig, Trainer};
    use graphop_morph::{EDGE_STATIC_DIM, NODE_STATIC_DIM};
    use graphop_tensor::{Adam, AdamConfig, Gradients};

    const CONTEXT: usize = 4 * NODE_STATIC_DIM + 3 * EDGE_STATIC_DIM;

    fn tiny(context_dim: usize) -> MlpWmConfig {
        MlpWmConfig {
            latent_dim: 16,
            hidden_dim: 32,
            simnorm_group: 4,
            init_std: 0.3,
            ..MlpWmConfig::for_family(11, 3, context_dim)
        }
    }

    fn batch(seed: u64) -> TrainingBatch {
        let mut src = SyntheticSource::new();
        let sb = graphop_morph::SegmentSource::next_batch(&mut src, seed, 6, 3).unwrap();
        TrainingBatch::from_segments(&sb).unwrap()
    }

    #[test]
    fn one_backward_reaches_every_parameter() {
        let mut m = MlpWm::new(tiny(CONTEXT), 1).unwrap();
        for (k, id) in m.params.ids().into_iter().enumerate() {
            let (r, c) = m.params.get(id).shape();
            *m.params.get_mut(id) = uniform(r, c, 500 + k as u64);
        }
        let b = batch(3);
        let mut grads = Gradients::new(&m.params);
        let mut ws = Workspace::new();
        let mut tape = Tape::new(&m.params, &mut ws);
        let out = m
            .total_loss(&mut tape, &b, &LossOptions::default())
            .unwrap();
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
    fn only_mlp_context_sees_the_static_attributes() {
        let b = batch(4);
        let mut other = b.morphology.clone();
        let g = other.graphs();
        other = MorphologyBatch::new(
            other.family().clone(),
            g,
            uniform(g * 4, NODE_STATIC_DIM, 9),
            uniform(g * 3, EDGE_STATIC_DIM, 10),
        )
        .unwrap();
        let obs = ObservationBatch {
            node_features: b.node_features[0].clone(),
            joint_state: b.joint_state[0].clone(),
            flat: Some(b.observations[0].clone()),
        };
        for (context, differs) in [(0, false), (CONTEXT, true)] {
            let mut m = MlpWm::new(tiny(context), 1).unwrap();
            let c1 = m.prepare(&b.morphology).unwrap();
            let c2 = m.prepare(&other).unwrap();
            let z1 = m.encode(&c1, &obs).unwrap();
            let z2 = m.encode(&c2, &obs).unwrap();
            assert_eq!(z1 != z2, differs, "{}", m.name());
            assert_eq!(m.decode(&c1, &z1).unwrap().shape(), (g, 11));
        }
    }

    #[test]
    fn adam_steps_lower_the_model_loss_and_the_trainer_runs_it() {
        let mut m = MlpWm::new(tiny(CONTEXT), 2).unwrap();
        let b = batch(5);
        let ids = m.trained_params();
        let mut opt = Adam::new(AdamConfig::adam(3e-3), &m.params, ids.clone()).unwrap();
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
                last = out.terms.total - m.cfg.loss.policy * out.terms.policy;
                first.get_or_insert(last);
                tape.backward(out.total, &mut grads).unwrap();
            }
            opt.step(&mut m.params, &grads).unwrap();
        }
        assert!(last < 0.7 * first.unwrap(), "{first:?} -> {last}");
        let dir = std::env::temp_dir().join(format!("graphop-wm-mlp-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let cfg = TrainConfig {
            steps: 2,
            batch_size: 4,
            horizon: 2,
            checkpoint_every: 1,
            ..TrainConfig::default()
        };
        let mut t = Trainer::new(MlpWm::new(tiny(0), 3).unwrap(), cfg, &dir).unwrap();
        t.run(&mut SyntheticSource::new(), |r| assert!(!r.skipped))
            .unwrap();
        assert_eq!(t.step_count(), 2);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
