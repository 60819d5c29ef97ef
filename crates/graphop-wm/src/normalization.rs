//! Train-only per-feature normalization of every model's inputs and targets.

use crate::error::{Result, input_err};
use crate::loss::{TrainingBatch, TrainingPairs};
use crate::world_model::{MorphologyBatch, ObservationBatch};
use graphop_morph::SegmentBatch;
use graphop_tensor::{ParamId, ParamStore, Tensor};

/// Standard deviations below this are treated as constant features (scale 1).
const MIN_STD: f64 = 1e-6;

/// Parameter ids of the normalization statistics of one model.
///
/// Raw features span four orders of magnitude (joint velocities of ±10 rad/s next to
/// positions of ±0.1 m, masses next to inertias), so every model of the crate reads and
/// predicts standardized features: `(x − mean) / std` per column, with statistics fitted on
/// training batches only ([`Trainer`](crate::trainer::Trainer) fits them from its `SegmentSource`
/// before the first step). The statistics live in the model's `ParamStore` under `norm.*` as
/// non-trained `2 × F` tensors (row 0 the mean, row 1 the std), so checkpoints carry them and
/// a resumed run reads the same values. A fresh model holds the identity (mean 0, std 1).
///
/// The gymnasium observation `[root qpos without x, q of each joint, root qvel, q̇ of each
/// joint]` is normalized layout-aware: the root columns per column, the joint columns with
/// statistics pooled over joints, so that one set of statistics serves every graph size.
/// Its one-step increments `o_{t+1} − o_t` get their own scale (`norm.delta_*`), the unit of
/// the increment-anchored decoder loss (see [`loss`](crate::loss)).
#[derive(Clone, Debug)]
pub struct Normalization {
    node: ParamId,
    joint: ParamId,
    obs_root: ParamId,
    obs_joint: ParamId,
    delta_root: ParamId,
    delta_joint: ParamId,
    node_static: ParamId,
    edge_static: ParamId,
    root_qpos: usize,
    root_qvel: usize,
}

fn identity(cols: usize) -> Tensor {
    let mut t = Tensor::zeros(2, cols);
    t.data_mut()[cols..].fill(1.0);
    t
}

/// Running first and second moments per column.
struct Moments {
    n: f64,
    sum: Vec<f64>,
    sq: Vec<f64>,
}

impl Moments {
    fn new(cols: usize) -> Self {
        Self {
            n: 0.0,
            sum: vec![0.0; cols],
            sq: vec![0.0; cols],
        }
    }

    fn push(&mut self, row: impl IntoIterator<Item = f32>) {
        self.n += 1.0;
        for ((s, q), v) in self.sum.iter_mut().zip(&mut self.sq).zip(row) {
            let v = f64::from(v);
            *s += v;
            *q += v * v;
        }
    }

    /// `2 × F` (mean; std), the scale floored to 1 for constant columns. With `rms` the
    /// mean is 0 and the scale the root mean square (for increments).
    fn tensor(&self, rms: bool) -> Tensor {
        let cols = self.sum.len();
        let n = self.n.max(1.0);
        let mut t = Tensor::zeros(2, cols);
        for c in 0..cols {
            let m = if rms { 0.0 } else { self.sum[c] / n };
            let sd = (self.sq[c] / n - m * m).max(0.0).sqrt();
            t.data_mut()[c] = m as f32;
            t.data_mut()[cols + c] = if sd < MIN_STD { 1.0 } else { sd as f32 };
        }
        t
    }
}

/// Moments of gymnasium observation rows: root columns each, joint `q` and `q̇` pooled.
struct ObsMoments {
    root: Moments,
    q: Moments,
    qd: Moments,
}

impl ObsMoments {
    fn new(root: usize) -> Self {
        Self {
            root: Moments::new(root),
            q: Moments::new(1),
            qd: Moments::new(1),
        }
    }

    fn push(&mut self, n: &Normalization, row: &[f32], joints: usize) {
        let mut r = Vec::with_capacity(self.root.sum.len());
        for (c, &v) in row.iter().enumerate() {
            match n.obs_column(c, joints) {
                Column::Root(_) => r.push(v),
                Column::Joint(0) => self.q.push([v]),
                Column::Joint(_) => self.qd.push([v]),
            }
        }
        self.root.push(r);
    }

    /// `(root 2 × R, joint 2 × 2)`.
    fn tensors(&self, rms: bool) -> (Tensor, Tensor) {
        let (q, qd) = (self.q.tensor(rms), self.qd.tensor(rms));
        let (q, qd) = (q.data(), qd.data());
        let joint =
            Tensor::from_vec(2, 2, vec![q[0], qd[0], q[1], qd[1]]).expect("a 2 x 2 statistic");
        (self.root.tensor(rms), joint)
    }
}

/// Where a column of the gymnasium observation comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Column {
    /// Root column `k` (qpos without x, then qvel).
    Root(usize),
    /// Joint `q` (0) or `q̇` (1).
    Joint(usize),
}

impl Normalization {
    /// Registers identity statistics `{prefix}.*` for node features of width `node_dynamic`,
    /// static attributes of widths `node_static` / `edge_static`, and a gymnasium observation
    /// with `root_qpos` + `root_qvel` root columns.
    pub fn new(
        store: &mut ParamStore,
        prefix: &str,
        node_dynamic: usize,
        node_static: usize,
        edge_static: usize,
        root_qpos: usize,
        root_qvel: usize,
    ) -> Result<Self> {
        let root = root_qpos + root_qvel;
        let mut add =
            |name: &str, cols: usize| store.add(format!("{prefix}.{name}"), identity(cols));
        Ok(Self {
            node: add("node", node_dynamic)?,
            joint: add("joint", 2)?,
            obs_root: add("obs_root", root)?,
            obs_joint: add("obs_joint", 2)?,
            delta_root: add("delta_root", root)?,
            delta_joint: add("delta_joint", 2)?,
            node_static: add("node_static", node_static)?,
            edge_static: add("edge_static", edge_static)?,
            root_qpos,
            root_qvel,
        })
    }

    /// The ids of every statistic (excluded from training).
    pub fn params(&self) -> Vec<ParamId> {
        vec![
            self.node,
            self.joint,
            self.obs_root,
            self.obs_joint,
            self.delta_root,
            self.delta_joint,
            self.node_static,
            self.edge_static,
        ]
    }

    /// Joint edges of a gymnasium observation of width `obs_dim`.
    fn joints_of(&self, obs_dim: usize) -> Result<usize> {
        let root = self.root_qpos + self.root_qvel;
        if obs_dim < root || !(obs_dim - root).is_multiple_of(2) {
            return Err(input_err(
                "observation",
                format!("width {obs_dim} is not {root} root columns plus (q, q̇) per joint"),
            ));
        }
        Ok((obs_dim - root) / 2)
    }

    /// Column `c` of the observation layout with `e` joints.
    fn obs_column(&self, c: usize, e: usize) -> Column {
        let (rp, rv) = (self.root_qpos, self.root_qvel);
        if c < rp {
            Column::Root(c)
        } else if c < rp + e {
            Column::Joint(0)
        } else if c < rp + e + rv {
            Column::Root(c - e)
        } else {
            Column::Joint(1)
        }
    }

    /// Fits every statistic on `batches` (training data only) and writes them into `store`.
    pub fn fit(&self, store: &mut ParamStore, batches: &[SegmentBatch]) -> Result<()> {
        let first = batches
            .first()
            .ok_or_else(|| input_err("normalization", "needs at least one batch"))?;
        let od = first.obs_dim();
        let (nd, pv, pe) = (
            store.get(self.node).cols(),
            store.get(self.node_static).cols(),
            store.get(self.edge_static).cols(),
        );
        let root = self.root_qpos + self.root_qvel;
        let mut fit = Fit {
            nd,
            pv,
            pe,
            od,
            e: self.joints_of(od)?,
            node: Moments::new(nd),
            joint: Moments::new(2),
            obs: ObsMoments::new(root),
            delta: ObsMoments::new(root),
            s_node: Moments::new(pv),
            s_edge: Moments::new(pe),
        };
        for b in batches {
            fit.push(self, b)?;
        }
        let (or, oj) = fit.obs.tensors(false);
        let (dr, dj) = fit.delta.tensors(true);
        let fitted = [
            ("node", fit.node.tensor(false)),
            ("joint", fit.joint.tensor(false)),
            ("obs_root", or),
            ("obs_joint", oj),
            ("delta_root", dr),
            ("delta_joint", dj),
            ("node_static", fit.s_node.tensor(false)),
            ("edge_static", fit.s_edge.tensor(false)),
        ];
        check_finite(&fitted)?;
        for (id, (_, t)) in self.params().into_iter().zip(fitted) {
            *store.get_mut(id) = t;
        }
        Ok(())
    }

    fn stats(store: &ParamStore, id: ParamId) -> (&[f32], &[f32]) {
        let t = store.get(id).data();
        t.split_at(t.len() / 2)
    }

    fn apply(t: &Tensor, mean: &[f32], std: &[f32], forward: bool) -> Result<Tensor> {
        if t.cols() != mean.len() {
            return Err(input_err(
                "normalization",
                format!("{} columns, statistics of {}", t.cols(), mean.len()),
            ));
        }
        let mut out = t.clone();
        for row in out.data_mut().chunks_exact_mut(mean.len()) {
            for ((v, m), s) in row.iter_mut().zip(mean).zip(std) {
                *v = if forward { (*v - m) / s } else { *v * s + m };
            }
        }
        Ok(out)
    }

    /// Per-column (mean, std) of the gymnasium observation of width `obs_dim`.
    pub fn observation_stats(
        &self,
        store: &ParamStore,
        obs_dim: usize,
    ) -> Result<(Vec<f32>, Vec<f32>)> {
        self.layout(store, obs_dim, self.obs_root, self.obs_joint)
    }

    /// Per-column scale of one-step observation increments in normalized units
    /// (`rms(o_{t+1} − o_t) / std(o)`), the unit of the increment loss.
    pub fn increment_scale(&self, store: &ParamStore, obs_dim: usize) -> Result<Vec<f32>> {
        let (_, o) = self.observation_stats(store, obs_dim)?;
        let (_, d) = self.layout(store, obs_dim, self.delta_root, self.delta_joint)?;
        Ok(d.iter().zip(&o).map(|(d, o)| d / o).collect())
    }

    fn layout(
        &self,
        store: &ParamStore,
        obs_dim: usize,
        root: ParamId,
        joint: ParamId,
    ) -> Result<(Vec<f32>, Vec<f32>)> {
        let e = self.joints_of(obs_dim)?;
        let (rm, rs) = Self::stats(store, root);
        let (jm, js) = Self::stats(store, joint);
        let (mut m, mut s) = (Vec::with_capacity(obs_dim), Vec::with_capacity(obs_dim));
        for c in 0..obs_dim {
            let (mean, std) = match self.obs_column(c, e) {
                Column::Root(k) => (rm[k], rs[k]),
                Column::Joint(k) => (jm[k], js[k]),
            };
            m.push(mean);
            s.push(std);
        }
        Ok((m, s))
    }

    /// Standardized gymnasium observations (G × obs_dim).
    pub fn observations(&self, store: &ParamStore, o: &Tensor) -> Result<Tensor> {
        let (m, s) = self.observation_stats(store, o.cols())?;
        Self::apply(o, &m, &s, true)
    }

    /// Gymnasium observations from standardized ones (the decoders' output in raw units).
    pub fn denormalize_observations(&self, store: &ParamStore, o: &Tensor) -> Result<Tensor> {
        let (m, s) = self.observation_stats(store, o.cols())?;
        Self::apply(o, &m, &s, false)
    }

    /// Standardized dynamic node features (G·N × node_dynamic).
    pub fn node_features(&self, store: &ParamStore, x: &Tensor) -> Result<Tensor> {
        let (m, s) = Self::stats(store, self.node);
        Self::apply(x, m, s, true)
    }

    /// The affine map `(scale, offset)` per column from the standardized observation's joint
    /// columns `(q, q̇)` to the standardized joint state: `x_js = x_obs · scale + offset`.
    pub fn observation_joint_to_joint_state(&self, store: &ParamStore) -> [(f32, f32); 2] {
        let (om, os) = Self::stats(store, self.obs_joint);
        let (jm, js) = Self::stats(store, self.joint);
        [0, 1].map(|c| (os[c] / js[c], (om[c] - jm[c]) / js[c]))
    }

    /// Standardized joint state `[q, q̇]` (G·E × 2).
    pub fn joint_state(&self, store: &ParamStore, x: &Tensor) -> Result<Tensor> {
        let (m, s) = Self::stats(store, self.joint);
        Self::apply(x, m, s, true)
    }

    /// One observation per graph, standardized.
    pub fn observation_batch(
        &self,
        store: &ParamStore,
        o: &ObservationBatch,
    ) -> Result<ObservationBatch> {
        Ok(ObservationBatch {
            node_features: self.node_features(store, &o.node_features)?,
            joint_state: self.joint_state(store, &o.joint_state)?,
            flat: o
                .flat
                .as_ref()
                .map(|f| self.observations(store, f))
                .transpose()?,
        })
    }

    /// The static side with standardized attributes.
    pub fn morphology(&self, store: &ParamStore, m: &MorphologyBatch) -> Result<MorphologyBatch> {
        let (nm, ns) = Self::stats(store, self.node_static);
        let (em, es) = Self::stats(store, self.edge_static);
        MorphologyBatch::new(
            m.family().clone(),
            m.graphs(),
            Self::apply(m.node_attributes(), nm, ns, true)?,
            Self::apply(m.edge_attributes(), em, es, true)?,
        )
    }

    /// A training batch with standardized node features, joint states, observations and
    /// static attributes (actions and rewards are kept as they are).
    pub fn training_batch(&self, store: &ParamStore, b: &TrainingBatch) -> Result<TrainingBatch> {
        Ok(TrainingBatch {
            morphology: self.morphology(store, &b.morphology)?,
            node_features: b
                .node_features
                .iter()
                .map(|x| self.node_features(store, x))
                .collect::<Result<_>>()?,
            joint_state: b
                .joint_state
                .iter()
                .map(|x| self.joint_state(store, x))
                .collect::<Result<_>>()?,
            actions: b.actions.clone(),
            rewards: b.rewards.clone(),
            terminated: b.terminated.clone(),
            observations: b
                .observations
                .iter()
                .map(|o| self.observations(store, o))
                .collect::<Result<_>>()?,
        })
    }

    /// Both sides of paired segments, standardized.
    pub fn training_pairs(&self, store: &ParamStore, p: &TrainingPairs) -> Result<TrainingPairs> {
        Ok(TrainingPairs {
            first: self.training_batch(store, &p.first)?,
            second: self.training_batch(store, &p.second)?,
        })
    }
}

/// The running moments of every statistic while [`Normalization::fit`] reads its batches.
struct Fit {
    nd: usize,
    pv: usize,
    pe: usize,
    od: usize,
    e: usize,
    node: Moments,
    joint: Moments,
    obs: ObsMoments,
    delta: ObsMoments,
    s_node: Moments,
    s_edge: Moments,
}

impl Fit {
    /// Adds one batch: node and joint features, observations and their increments within
    /// each segment, and the static attributes of its graphs.
    fn push(&mut self, norm: &Normalization, b: &SegmentBatch) -> Result<()> {
        let (nd, od, e) = (self.nd, self.od, self.e);
        if b.obs_dim() != od {
            return Err(input_err(
                "normalization",
                "batches of different observation widths",
            ));
        }
        for row in b.node_features().chunks_exact(nd) {
            self.node.push(row.iter().copied());
        }
        for row in b.edge_state().chunks_exact(2) {
            self.joint.push(row.iter().copied());
        }
        let (h, g) = (b.horizon(), b.batch_size());
        let obs = b.observations();
        for row in obs.chunks_exact(od) {
            self.obs.push(norm, row, e);
        }
        // Increments between consecutive observations of a segment: observation k of
        // segment s is row k·G + s.
        let row = |k: usize, s: usize| &obs[(k * g + s) * od..(k * g + s + 1) * od];
        for k in 0..h {
            for s in 0..g {
                let d: Vec<f32> = row(k + 1, s)
                    .iter()
                    .zip(row(k, s))
                    .map(|(x, y)| x - y)
                    .collect();
                self.delta.push(norm, &d, e);
            }
        }
        for st in b.statics() {
            for row in st.node_attrs().chunks_exact(self.pv) {
                self.s_node.push(row.iter().copied());
            }
            for row in st.edge_attrs().chunks_exact(self.pe) {
                self.s_edge.push(row.iter().copied());
            }
        }
        Ok(())
    }
}

/// Refuses a fitted statistic that is not finite, naming it, its row and its column.
fn check_finite(fitted: &[(&str, Tensor)]) -> Result<()> {
    for (name, t) in fitted {
        if let Some(c) = t.data().iter().position(|v| !v.is_finite()) {
            return Err(input_err(
                format!("normalization.{name}"),
                format!(
                    "statistic {} of column {} is not finite (non-finite training features)",
                    if c < t.cols() { "mean" } else { "std" },
                    c % t.cols()
                ),
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::SyntheticSource;
    use graphop_morph::{EDGE_STATIC_DIM, NODE_DYNAMIC_DIM, NODE_STATIC_DIM, SegmentSource};

    /// Unfitted statistics of graphop-morph's feature widths (2 body types, 3 joints).
    fn unfitted() -> (ParamStore, Normalization) {
        let mut store = ParamStore::new();
        let n = Normalization::new(
            &mut store,
            "norm",
            NODE_DYNAMIC_DIM,
            NODE_STATIC_DIM,
            EDGE_STATIC_DIM,
            2,
            3,
        )
        .unwrap();
        (store, n)
    }

    fn fitted(batches: &[SegmentBatch]) -> (ParamStore, Normalization) {
        let (mut store, n) = unfitted();
        n.fit(&mut store, batches).unwrap();
        (store, n)
    }

    /// Per-column mean and std of the rows of `t`.
    fn column_moments(t: &Tensor) -> Vec<(f64, f64)> {
        let c = t.cols();
        (0..c)
            .map(|j| {
                let v: Vec<f64> = t.data()[j..]
                    .iter()
                    .step_by(c)
                    .map(|&x| f64::from(x))
                    .collect();
                let m = v.iter().sum::<f64>() / v.len() as f64;
                let var = v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / v.len() as f64;
                (m, var.sqrt())
            })
            .collect()
    }

    #[test]
    fn fitted_statistics_standardize_the_training_features() {
        let mut src = SyntheticSource::new();
        let b = src.next_batch(3, 64, 3).unwrap();
        let (store, n) = fitted(std::slice::from_ref(&b));
        let nd = NODE_DYNAMIC_DIM;
        let raw = Tensor::from_slice(b.node_features().len() / nd, nd, b.node_features()).unwrap();
        // The raw synthetic features are uniform (std ≈ 0.58): identity statistics fail here.
        for (m, sd) in column_moments(&n.node_features(&store, &raw).unwrap()) {
            assert!(
                m.abs() < 1e-4 && (sd - 1.0).abs() < 1e-3,
                "mean {m}, std {sd}"
            );
        }
        let od = b.obs_dim();
        let obs = Tensor::from_slice(b.observations().len() / od, od, b.observations()).unwrap();
        let z = n.observations(&store, &obs).unwrap();
        // Root columns are standardized each; joint columns pooled over joints.
        let cols = column_moments(&z);
        for c in [0, 1, 5, 6, 7] {
            assert!(
                cols[c].0.abs() < 1e-4 && (cols[c].1 - 1.0).abs() < 1e-3,
                "{c}: {:?}",
                cols[c]
            );
        }
        let back = n.denormalize_observations(&store, &z).unwrap();
        for (x, y) in back.data().iter().zip(obs.data()) {
            assert!((x - y).abs() < 1e-5);
        }
        // Increments of uniform features are of the order of the features themselves.
        assert!(
            n.increment_scale(&store, od)
                .unwrap()
                .iter()
                .all(|&s| s > 0.5 && s < 3.0)
        );
    }

    #[test]
    fn non_finite_features_are_an_error_and_widths_are_checked() {
        let src = SyntheticSource::new();
        let h = 2;
        let mut node_features = vec![0.5; (h + 1) * 4 * NODE_DYNAMIC_DIM];
        node_features[5] = f32::INFINITY;
        let seg = graphop_morph::Segment {
            graph: 0,
            node_features,
            edge_state: vec![0.1; (h + 1) * 6],
            actions: vec![0.0; h * 3],
            rewards: vec![0.0; h],
            terminated: vec![false; h],
            healthy: vec![true; h + 1],
            observations: vec![0.2; (h + 1) * 11],
        };
        let b = SegmentBatch::from_segments(src.statics.clone(), &[seg], h, 11).unwrap();
        let (mut store, n) = unfitted();
        let err = n.fit(&mut store, &[b]).unwrap_err().to_string();
        assert!(err.starts_with("normalization.node:"), "{err}");
        assert!(
            store.get(n.params()[0]).data()[NODE_DYNAMIC_DIM..]
                .iter()
                .all(|&s| s == 1.0),
            "a failed fit leaves the identity"
        );
        let err = n
            .observations(&store, &Tensor::zeros(2, 6))
            .unwrap_err()
            .to_string();
        assert!(err.contains("not 5 root columns plus"), "{err}");
    }
}
