//! The reverse-mode tape: a flat arena of nodes whose index order is a topological order.
//!
//! A [`Workspace`] owns everything that survives between steps (node storage, a pool of
//! buffers keyed by length, registered index arrays); a [`Tape`] borrows it together with
//! the [`ParamStore`] for one forward/backward pass and gives every buffer back to the pool
//! when dropped, so a warmed-up training step allocates nothing new.
//!
//! In no-grad mode ([`Tape::no_grad`]) ops compute their values and record no backward
//! information: nothing is saved for a backward pass and no gradient buffer is ever taken.

use crate::error::{Result, Shape, TensorError};
use crate::ops::Op;
use crate::param::{Gradients, ParamId, ParamStore};
use crate::tensor::Tensor;
use faer::Par;
use std::collections::HashMap;

/// Handle of a value recorded on a [`Tape`]; cheap to copy. Carries its shape.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Var {
    pub(crate) id: u32,
    pub(crate) generation: u32,
    pub(crate) rows: u32,
    pub(crate) cols: u32,
}

impl Var {
    /// Number of rows.
    pub fn rows(self) -> usize {
        self.rows as usize
    }

    /// Number of columns.
    pub fn cols(self) -> usize {
        self.cols as usize
    }

    /// `(rows, cols)`.
    pub fn shape(self) -> (usize, usize) {
        (self.rows as usize, self.cols as usize)
    }

    /// Number of entries.
    pub fn len(self) -> usize {
        self.rows() * self.cols()
    }

    /// Whether the value has no entries.
    pub fn is_empty(self) -> bool {
        self.len() == 0
    }

    pub(crate) fn shp(self) -> Shape {
        Shape(self.rows(), self.cols())
    }

    pub(crate) fn idx(self) -> usize {
        self.id as usize
    }
}

/// Handle of an index array registered on a [`Tape`] with [`Tape::index`]: graph
/// membership of nodes, source rows of a gather, target rows of a scatter.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Idx {
    pub(crate) id: u32,
    pub(crate) generation: u32,
    pub(crate) len: usize,
    pub(crate) bound: usize,
}

impl Idx {
    /// Number of entries.
    pub fn len(self) -> usize {
        self.len
    }

    /// Whether the array is empty.
    pub fn is_empty(self) -> bool {
        self.len == 0
    }

    /// Exclusive upper bound of the entries (number of segments or of source rows).
    pub fn bound(self) -> usize {
        self.bound
    }
}

/// Buffers recycled by length.
#[derive(Debug, Default)]
pub(crate) struct Pool {
    free: HashMap<usize, Vec<Vec<f32>>>,
}

impl Pool {
    /// A buffer of length `n` with unspecified (stale but initialized) contents.
    pub(crate) fn take(&mut self, n: usize) -> Vec<f32> {
        if n == 0 {
            return Vec::new();
        }
        match self.free.get_mut(&n).and_then(Vec::pop) {
            Some(v) => v,
            None => vec![0.0; n],
        }
    }

    /// A zeroed buffer of length `n`.
    pub(crate) fn take_zeroed(&mut self, n: usize) -> Vec<f32> {
        let mut v = self.take(n);
        v.fill(0.0);
        v
    }

    /// Returns a buffer for reuse.
    pub(crate) fn give(&mut self, v: Vec<f32>) {
        if v.is_empty() {
            return;
        }
        self.free.entry(v.len()).or_default().push(v);
    }
}

/// One recorded value and how it was produced.
#[derive(Debug)]
pub(crate) struct Node {
    pub(crate) op: Op,
    pub(crate) rows: usize,
    pub(crate) cols: usize,
    /// The value (empty for parameters, which are read from the store).
    pub(crate) value: Vec<f32>,
    /// State saved for backward (empty when none or in no-grad mode).
    pub(crate) aux: Vec<f32>,
    pub(crate) needs_grad: bool,
}

/// Storage that survives between passes: node arena, buffer pool, index arrays.
#[derive(Debug)]
pub struct Workspace {
    pub(crate) nodes: Vec<Node>,
    pub(crate) grads: Vec<Vec<f32>>,
    pub(crate) pool: Pool,
    pub(crate) param_nodes: Vec<u32>,
    pub(crate) indices: Vec<Vec<u32>>,
    /// Per index slot, the key and bound of the array it holds if it was registered by
    /// [`Tape::index_keyed`] (empty otherwise).
    pub(crate) index_keys: Vec<Vec<usize>>,
    pub(crate) n_indices: usize,
    pub(crate) links: Vec<usize>,
    pub(crate) generation: u32,
    pub(crate) par: Par,
}

impl Default for Workspace {
    fn default() -> Self {
        Self::new()
    }
}

impl Workspace {
    /// An empty workspace whose matrix products run sequentially (`Par::Seq`).
    pub fn new() -> Self {
        Self {
            nodes: Vec::new(),
            grads: Vec::new(),
            pool: Pool::default(),
            param_nodes: Vec::new(),
            indices: Vec::new(),
            index_keys: Vec::new(),
            n_indices: 0,
            links: Vec::new(),
            generation: 0,
            par: Par::Seq,
        }
    }

    /// Sets the parallelism faer uses for the matrix products of tapes on this workspace
    /// (default `Par::Seq`: parallelism is meant to live above the kernels).
    pub fn set_parallelism(&mut self, par: Par) {
        self.par = par;
    }

    /// The parallelism of matrix products.
    pub fn parallelism(&self) -> Par {
        self.par
    }

    /// Number of pooled buffers and their total length in f32 (for diagnostics).
    pub fn pooled(&self) -> (usize, usize) {
        self.pool
            .free
            .iter()
            .fold((0, 0), |(n, l), (len, v)| (n + v.len(), l + len * v.len()))
    }
}

/// Constants one tape can borrow ([`Tape::constant_ref`]); later ones are copied.
pub const MAX_LENT: usize = 16;

/// One forward (and optionally backward) pass over a borrowed [`ParamStore`].
pub struct Tape<'a> {
    pub(crate) params: &'a ParamStore,
    pub(crate) ws: &'a mut Workspace,
    pub(crate) grad_enabled: bool,
    pub(crate) generation: u32,
    /// The constants borrowed for the tape's lifetime (the first `n_lent`).
    pub(crate) lent: [&'a [f32]; MAX_LENT],
    pub(crate) n_lent: usize,
}

impl<'a> Tape<'a> {
    /// A tape that records for backward.
    pub fn new(params: &'a ParamStore, ws: &'a mut Workspace) -> Self {
        Self::start(params, ws, true)
    }

    /// A tape that records nothing for backward (inference, planning rollouts).
    pub fn no_grad(params: &'a ParamStore, ws: &'a mut Workspace) -> Self {
        Self::start(params, ws, false)
    }

    fn start(params: &'a ParamStore, ws: &'a mut Workspace, grad_enabled: bool) -> Self {
        crate::profile::restart();
        ws.generation = ws.generation.wrapping_add(1);
        ws.param_nodes.clear();
        ws.param_nodes.resize(params.len(), u32::MAX);
        ws.n_indices = 0;
        ws.links.clear();
        let generation = ws.generation;
        Self {
            params,
            ws,
            grad_enabled,
            generation,
            lent: [&[]; MAX_LENT],
            n_lent: 0,
        }
    }

    /// Whether this tape records for backward.
    pub fn grad_enabled(&self) -> bool {
        self.grad_enabled
    }

    /// The parameter store this tape reads.
    pub fn params(&self) -> &'a ParamStore {
        self.params
    }

    /// Number of nodes recorded so far.
    pub fn len(&self) -> usize {
        self.ws.nodes.len()
    }

    /// Whether nothing has been recorded.
    pub fn is_empty(&self) -> bool {
        self.ws.nodes.is_empty()
    }

    // ----- leaves -------------------------------------------------------------------------

    /// A parameter as a value with gradient (cached: the same id gives the same `Var`).
    pub fn param(&mut self, id: ParamId) -> Var {
        let cached = self.ws.param_nodes[id.0];
        if cached != u32::MAX {
            return self.var_of(cached as usize);
        }
        let p = self.params.get(id);
        let v = self.push_node(
            p.rows(),
            p.cols(),
            Vec::new(),
            Vec::new(),
            Op::Param(id),
            self.grad_enabled,
        );
        self.ws.param_nodes[id.0] = v.id;
        v
    }

    /// A parameter as a constant: its value without a gradient path (TD-MPC2's "detached"
    /// Q in the policy loss), read from the store where it lives (not copied).
    pub fn param_detached(&mut self, id: ParamId) -> Var {
        let p = self.params.get(id);
        let op = Op::DetachedParam(id);
        self.push_node(p.rows(), p.cols(), Vec::new(), Vec::new(), op, false)
    }

    /// A constant input (no gradient), copied from `t`.
    pub fn constant(&mut self, t: &Tensor) -> Var {
        self.copy_constant(t.rows(), t.cols(), t.data())
    }

    /// A constant input (no gradient), copied from a row-major slice.
    pub fn constant_from(&mut self, rows: usize, cols: usize, data: &[f32]) -> Result<Var> {
        if data.len() != rows * cols {
            return Err(TensorError::DataLength {
                op: "constant_from",
                len: data.len(),
                shape: Shape(rows, cols),
            });
        }
        Ok(self.copy_constant(rows, cols, data))
    }

    /// [`Tape::constant_from`] of a slice known to fill `rows × cols`.
    fn copy_constant(&mut self, rows: usize, cols: usize, data: &[f32]) -> Var {
        let mut buf = self.ws.pool.take(data.len());
        buf.copy_from_slice(data);
        self.push_node(rows, cols, buf, Vec::new(), Op::Constant, false)
    }

    /// A constant input (no gradient) borrowed from `t` for the tape's lifetime instead of
    /// copied (up to `MAX_LENT` (16) per tape; further ones are copied as by
    /// [`Tape::constant`]).
    pub fn constant_ref(&mut self, t: &'a Tensor) -> Var {
        self.lend(t.rows(), t.cols(), t.data())
    }

    /// [`Tape::constant_ref`] of a row-major slice.
    pub fn constant_ref_from(&mut self, rows: usize, cols: usize, data: &'a [f32]) -> Result<Var> {
        if data.len() != rows * cols {
            return Err(TensorError::DataLength {
                op: "constant_ref_from",
                len: data.len(),
                shape: Shape(rows, cols),
            });
        }
        Ok(self.lend(rows, cols, data))
    }

    /// [`Tape::constant_ref_from`] of a slice known to fill `rows × cols`.
    fn lend(&mut self, rows: usize, cols: usize, data: &'a [f32]) -> Var {
        if self.n_lent == MAX_LENT {
            return self.copy_constant(rows, cols, data);
        }
        let i = self.n_lent;
        self.lent[i] = data;
        self.n_lent += 1;
        self.push_node(rows, cols, Vec::new(), Vec::new(), Op::Lent(i), false)
    }

    /// A constant filled with `value`.
    pub fn full(&mut self, rows: usize, cols: usize, value: f32) -> Var {
        let mut buf = self.ws.pool.take(rows * cols);
        buf.fill(value);
        self.push_node(rows, cols, buf, Vec::new(), Op::Constant, false)
    }

    /// A leaf input with gradient: after [`Tape::backward`] its gradient is read with
    /// [`Tape::grad`] (gradients with respect to inputs, Jacobian diagnostics, gradient checks).
    /// In no-grad mode it is a constant.
    pub fn variable(&mut self, t: &Tensor) -> Var {
        let mut buf = self.ws.pool.take(t.len());
        buf.copy_from_slice(t.data());
        let ng = self.grad_enabled;
        self.push_node(t.rows(), t.cols(), buf, Vec::new(), Op::Variable, ng)
    }

    /// A constant of `rows × cols` written in place by `fill`, which receives a pooled
    /// buffer of `rows · cols` entries with stale contents and must overwrite every entry
    /// (saves the copy of [`Tape::constant_from`] for values assembled per pass).
    pub fn constant_with(
        &mut self,
        rows: usize,
        cols: usize,
        fill: impl FnOnce(&mut [f32]),
    ) -> Var {
        let mut buf = self.ws.pool.take(rows * cols);
        fill(&mut buf);
        self.push_node(rows, cols, buf, Vec::new(), Op::Constant, false)
    }

    /// Registers an index array whose entries must lie in `0..bound`: for segment ops the
    /// segment (graph) of each row and the number of segments; for gathers the source row of
    /// each output row and the number of source rows; for scatters the target row of each
    /// input row and the number of output rows.
    pub fn index(&mut self, entries: &[usize], bound: usize) -> Result<Idx> {
        self.index_from(entries.iter().copied(), bound)
    }

    /// [`Tape::index`] of entries produced by an iterator, written straight into the
    /// workspace's index storage (no intermediate vector).
    pub fn index_from(
        &mut self,
        entries: impl IntoIterator<Item = usize>,
        bound: usize,
    ) -> Result<Idx> {
        let slot = self.index_slot(bound)?;
        self.ws.index_keys[slot].clear();
        let buf = &mut self.ws.indices[slot];
        buf.clear();
        buf.extend(entries.into_iter().map(|e| e.min(u32::MAX as usize) as u32));
        self.finish_index(slot, bound)
    }

    /// [`Tape::index`] of the array that `fill` appends to an empty vector, named by `key`
    /// (which must determine the entries, e.g. a topology, a batch size and which array):
    /// when this workspace's next slot still holds the array of the same key and bound from
    /// an earlier tape (the same registration as on the previous pass), it is reused and
    /// `fill` is not run.
    pub fn index_keyed(
        &mut self,
        key: &[usize],
        bound: usize,
        fill: impl FnOnce(&mut Vec<u32>),
    ) -> Result<Idx> {
        let slot = self.index_slot(bound)?;
        let stored = &self.ws.index_keys[slot];
        if stored.len() == key.len() + 1
            && stored[..key.len()] == *key
            && stored[key.len()] == bound
        {
            // Checked against the same bound when it was filled.
            return Ok(self.hand_out(slot, bound));
        }
        self.ws.index_keys[slot].clear();
        let buf = &mut self.ws.indices[slot];
        buf.clear();
        fill(buf);
        let idx = self.finish_index(slot, bound)?;
        let stored = &mut self.ws.index_keys[slot];
        stored.extend_from_slice(key);
        stored.push(bound);
        Ok(idx)
    }

    /// The next index slot (created if new), refusing bounds beyond `u32`.
    fn index_slot(&mut self, bound: usize) -> Result<usize> {
        if bound > u32::MAX as usize {
            return Err(TensorError::Invalid {
                op: "index",
                reason: format!("bound {bound} does not fit in u32"),
            });
        }
        let slot = self.ws.n_indices;
        if slot == self.ws.indices.len() {
            self.ws.indices.push(Vec::new());
            self.ws.index_keys.push(Vec::new());
        }
        Ok(slot)
    }

    /// Checks the entries of `slot` against `bound` and hands the slot out.
    fn finish_index(&mut self, slot: usize, bound: usize) -> Result<Idx> {
        let buf = &self.ws.indices[slot];
        if let Some((position, &value)) =
            buf.iter().enumerate().find(|&(_, &e)| e as usize >= bound)
        {
            self.ws.index_keys[slot].clear();
            return Err(TensorError::IndexOutOfBounds {
                op: "index",
                position,
                value: value as usize,
                bound,
            });
        }
        Ok(self.hand_out(slot, bound))
    }

    /// The handle of index slot `slot` (the next one), counted as used.
    fn hand_out(&mut self, slot: usize, bound: usize) -> Idx {
        self.ws.n_indices += 1;
        Idx {
            id: slot as u32,
            generation: self.generation,
            len: self.ws.indices[slot].len(),
            bound,
        }
    }

    // ----- reading values -----------------------------------------------------------------

    /// The value of `v`, row-major.
    pub fn value(&self, v: Var) -> &[f32] {
        self.val(v.idx())
    }

    /// The value of `v` copied into a [`Tensor`].
    pub fn to_tensor(&self, v: Var) -> Tensor {
        Tensor::from_slice(v.rows(), v.cols(), self.value(v)).expect("node value fills its shape")
    }

    /// The single entry of a `1 × 1` value.
    pub fn scalar(&self, v: Var) -> Result<f32> {
        if v.shape() != (1, 1) {
            return Err(TensorError::Invalid {
                op: "scalar",
                reason: format!("expected a [1 x 1] value, got {}", v.shp()),
            });
        }
        Ok(self.value(v)[0])
    }

    /// The gradient of a [`Tape::variable`] after [`Tape::backward`] (`None` if no gradient
    /// reached it).
    pub fn grad(&self, v: Var) -> Option<&[f32]> {
        let g = self.ws.grads.get(v.idx())?;
        (!g.is_empty()).then_some(g.as_slice())
    }

    /// Gives the buffers of `v` back to the pool before the tape ends (no-grad rollouts that
    /// keep only their latest state). `v` must not be used afterwards; on a grad tape the
    /// call is ignored for values backward may need.
    pub fn release(&mut self, v: Var) {
        if self.grad_enabled {
            return;
        }
        let node = &mut self.ws.nodes[v.idx()];
        if matches!(node.op, Op::Param(_)) {
            return;
        }
        let value = std::mem::take(&mut node.value);
        self.ws.pool.give(value);
    }

    // ----- backward -----------------------------------------------------------------------

    /// Reverse pass from the `1 × 1` value `loss`: adds d loss / d θ into `grads` for every
    /// parameter on the path (gradients accumulate; call [`Gradients::zero`] between steps).
    pub fn backward(&mut self, loss: Var, grads: &mut Gradients) -> Result<()> {
        self.check("backward", loss)?;
        if loss.shape() != (1, 1) {
            return Err(TensorError::Backward {
                reason: format!("loss must be [1 x 1], got {}", loss.shp()),
            });
        }
        self.backward_seeded(loss, &[1.0], grads)
    }

    /// Reverse pass from any value `out` with the given output gradient (`seed`, row-major,
    /// the shape of `out`): a vector–Jacobian product.
    pub fn backward_seeded(&mut self, out: Var, seed: &[f32], grads: &mut Gradients) -> Result<()> {
        self.check("backward", out)?;
        if !self.grad_enabled {
            return Err(TensorError::Backward {
                reason: "tape was recorded in no-grad mode".into(),
            });
        }
        if seed.len() != out.len() {
            return Err(TensorError::DataLength {
                op: "backward_seeded",
                len: seed.len(),
                shape: out.shp(),
            });
        }
        if grads.len() != self.params.len() {
            return Err(TensorError::Backward {
                reason: format!(
                    "gradients cover {} parameters but the store has {}",
                    grads.len(),
                    self.params.len()
                ),
            });
        }
        let Workspace {
            nodes,
            grads: node_grads,
            pool,
            indices,
            links,
            par,
            ..
        } = &mut *self.ws;
        let nodes: &[Node] = nodes;
        if !nodes[out.idx()].needs_grad {
            return Err(TensorError::Backward {
                reason: "the value does not depend on any parameter or variable".into(),
            });
        }
        if node_grads.len() < nodes.len() {
            node_grads.resize_with(nodes.len(), Vec::new);
        }
        let mut ctx = Ctx {
            nodes,
            params: self.params,
            lent: &self.lent,
            indices,
            links,
            grads: node_grads,
            pool,
            pgrads: grads,
            par: *par,
        };
        match nodes[out.idx()].op {
            Op::Param(id) => {
                for (g, s) in ctx.pgrads.slice_mut(id).iter_mut().zip(seed) {
                    *g += s;
                }
                return Ok(());
            }
            _ => {
                let g = ctx.grad(out.idx());
                for (g, s) in g.iter_mut().zip(seed) {
                    *g += s;
                }
            }
        }
        for i in (0..=out.idx()).rev() {
            if ctx.grads[i].is_empty() {
                continue;
            }
            let node = &nodes[i];
            if matches!(node.op, Op::Variable) {
                continue;
            }
            let g = std::mem::take(&mut ctx.grads[i]);
            let clock = crate::profile::clock();
            crate::ops::backward(&mut ctx, node, i, &g);
            crate::profile::backward(node.op.kind(), clock);
            ctx.pool.give(g);
        }
        Ok(())
    }

    // ----- internals ----------------------------------------------------------------------

    pub(crate) fn check(&self, op: &'static str, v: Var) -> Result<()> {
        if v.generation != self.generation || v.idx() >= self.ws.nodes.len() {
            return Err(TensorError::ForeignHandle {
                op,
                found: v.generation,
                expected: self.generation,
            });
        }
        Ok(())
    }

    pub(crate) fn check_idx(&self, op: &'static str, i: Idx) -> Result<()> {
        if i.generation != self.generation || i.id as usize >= self.ws.n_indices {
            return Err(TensorError::ForeignHandle {
                op,
                found: i.generation,
                expected: self.generation,
            });
        }
        Ok(())
    }

    pub(crate) fn var_of(&self, id: usize) -> Var {
        let n = &self.ws.nodes[id];
        Var {
            id: id as u32,
            generation: self.generation,
            rows: n.rows as u32,
            cols: n.cols as u32,
        }
    }

    pub(crate) fn val(&self, id: usize) -> &[f32] {
        let n = &self.ws.nodes[id];
        held_outside(n.op, self.params, &self.lent).unwrap_or(&n.value)
    }

    /// Runs `f` on `v`'s value and the workspace together: a value held outside the tape is
    /// read where it lives; a node's own value is moved out for the call (so the pool cannot
    /// hand it out meanwhile) and back.
    pub(crate) fn with_value_and_ws<R>(
        &mut self,
        v: Var,
        f: impl FnOnce(&[f32], &mut Workspace) -> R,
    ) -> R {
        let id = v.idx();
        let outside = held_outside(self.ws.nodes[id].op, self.params, &self.lent);
        let owned = std::mem::take(&mut self.ws.nodes[id].value);
        let r = f(outside.unwrap_or(&owned), self.ws);
        self.ws.nodes[id].value = owned;
        r
    }

    pub(crate) fn idx_entries(&self, i: Idx) -> &[u32] {
        &self.ws.indices[i.id as usize]
    }

    pub(crate) fn needs(&self, v: Var) -> bool {
        self.grad_enabled && self.ws.nodes[v.idx()].needs_grad
    }

    pub(crate) fn take(&mut self, n: usize) -> Vec<f32> {
        self.ws.pool.take(n)
    }

    /// Records a node; `op` is replaced by `Op::Constant` (and `aux` dropped to the pool)
    /// when no gradient is needed.
    pub(crate) fn push(
        &mut self,
        rows: usize,
        cols: usize,
        value: Vec<f32>,
        aux: Vec<f32>,
        op: Op,
        needs_grad: bool,
    ) -> Var {
        if needs_grad && self.grad_enabled {
            self.push_node(rows, cols, value, aux, op, true)
        } else {
            // Profiled as the op that computed it, then recorded as a constant.
            crate::profile::forward(op.kind());
            self.ws.pool.give(aux);
            self.push_node(rows, cols, value, Vec::new(), Op::Constant, false)
        }
    }

    fn push_node(
        &mut self,
        rows: usize,
        cols: usize,
        value: Vec<f32>,
        aux: Vec<f32>,
        op: Op,
        needs_grad: bool,
    ) -> Var {
        debug_assert!(
            matches!(op, Op::Param(_) | Op::Lent(_) | Op::DetachedParam(_))
                || value.len() == rows * cols
        );
        crate::profile::forward(op.kind());
        let id = self.ws.nodes.len();
        self.ws.nodes.push(Node {
            op,
            rows,
            cols,
            value,
            aux,
            needs_grad,
        });
        Var {
            id: id as u32,
            generation: self.generation,
            rows: rows as u32,
            cols: cols as u32,
        }
    }
}

impl Drop for Tape<'_> {
    fn drop(&mut self) {
        let Workspace {
            nodes, grads, pool, ..
        } = &mut *self.ws;
        for n in nodes.drain(..) {
            pool.give(n.value);
            pool.give(n.aux);
        }
        for g in grads.iter_mut() {
            pool.give(std::mem::take(g));
        }
    }
}

/// The value of a node whose op keeps it outside the node: a parameter's in the store, a
/// borrowed constant's in the tape's lent slices.
fn held_outside<'a>(op: Op, params: &'a ParamStore, lent: &[&'a [f32]]) -> Option<&'a [f32]> {
    match op {
        Op::Param(p) | Op::DetachedParam(p) => Some(params.get(p).data()),
        Op::Lent(i) => Some(lent[i]),
        _ => None,
    }
}

/// What a backward function sees: values, saved state, and gradient accumulators.
pub(crate) struct Ctx<'a> {
    pub(crate) nodes: &'a [Node],
    pub(crate) params: &'a ParamStore,
    pub(crate) lent: &'a [&'a [f32]],
    pub(crate) indices: &'a [Vec<u32>],
    pub(crate) links: &'a [usize],
    pub(crate) grads: &'a mut [Vec<f32>],
    pub(crate) pool: &'a mut Pool,
    pub(crate) pgrads: &'a mut Gradients,
    pub(crate) par: Par,
}

impl<'a> Ctx<'a> {
    /// Value of node `j`.
    pub(crate) fn val(&self, j: usize) -> &'a [f32] {
        let nodes: &'a [Node] = self.nodes;
        held_outside(nodes[j].op, self.params, self.lent).unwrap_or(&nodes[j].value)
    }

    /// Index array `i`.
    pub(crate) fn index(&self, i: u32) -> &'a [u32] {
        let indices: &'a [Vec<u32>] = self.indices;
        &indices[i as usize]
    }

    /// Whether node `j` takes a gradient.
    pub(crate) fn needs(&self, j: usize) -> bool {
        self.nodes[j].needs_grad
    }

    /// The zero-initialized gradient accumulator of node `j` (call only if `needs(j)`).
    pub(crate) fn grad(&mut self, j: usize) -> &mut [f32] {
        self.grad_fresh(j, true).0
    }

    /// The gradient accumulator of node `j` and whether it was just created. With
    /// `zero = false` a fresh accumulator holds stale values and the caller must overwrite
    /// it instead of adding.
    pub(crate) fn grad_fresh(&mut self, j: usize, zero: bool) -> (&mut [f32], bool) {
        let node = &self.nodes[j];
        debug_assert!(node.needs_grad);
        if let Op::Param(p) = node.op {
            return (self.pgrads.slice_mut(p), false);
        }
        let fresh = self.grads[j].is_empty();
        if fresh {
            let n = node.rows * node.cols;
            self.grads[j] = if zero {
                self.pool.take_zeroed(n)
            } else {
                self.pool.take(n)
            };
        }
        (&mut self.grads[j], fresh && !zero)
    }

    /// A scratch buffer (give it back with [`Ctx::give`]).
    pub(crate) fn scratch(&mut self, n: usize) -> Vec<f32> {
        self.pool.take(n)
    }

    /// Returns a scratch buffer.
    pub(crate) fn give(&mut self, v: Vec<f32>) {
        self.pool.give(v);
    }
}

#[cfg(test)]
mod tests {
    use super::{MAX_LENT, Tape, Workspace};
    use crate::testutil::rand_t;
    use crate::{Gradients, ParamStore};

    #[test]
    fn a_borrowed_constant_acts_as_a_copied_one() {
        let mut store = ParamStore::new();
        let w = store.add("w", rand_t(3, 2, -1.0, 1.0, 1)).unwrap();
        let (x, target) = (rand_t(4, 3, -1.0, 1.0, 2), rand_t(4, 2, -1.0, 1.0, 3));
        let mut ws = Workspace::new();
        let mut run = |lend: bool| {
            let mut grads = Gradients::new(&store);
            let mut t = Tape::new(&store, &mut ws);
            let (xv, tv) = if lend {
                (t.constant_ref(&x), t.constant_ref(&target))
            } else {
                (t.constant(&x), t.constant(&target))
            };
            assert_eq!(t.value(xv), x.data());
            let wv = t.param(w);
            // The borrowed value is read by the forward and by the backward (dL/dw = xᵀ·g).
            let y = t.matmul(xv, wv).unwrap();
            let loss = t.mse(y, tv).unwrap();
            t.backward(loss, &mut grads).unwrap();
            (t.scalar(loss).unwrap(), grads.get(w).data().to_vec())
        };
        assert_eq!(run(true), run(false));
    }

    #[test]
    fn indices_from_iterators_and_constants_written_in_place_act_as_copied_ones() {
        let store = ParamStore::new();
        let mut ws = Workspace::new();
        let mut t = Tape::no_grad(&store, &mut ws);
        let a = t.index(&[2, 0, 1], 3).unwrap();
        let b = t.index_from([2, 0, 1], 3).unwrap();
        assert_eq!(t.idx_entries(a), t.idx_entries(b));
        assert_eq!((b.len(), b.bound()), (3, 3));
        match t.index_from([0, 4, 1, 5], 3) {
            Err(crate::TensorError::IndexOutOfBounds {
                position, value, ..
            }) => assert_eq!((position, value), (1, 4)),
            other => panic!("expected an out-of-bounds error, got {other:?}"),
        }
        let c = t.constant_with(2, 2, |buf| buf.copy_from_slice(&[1.0, -0.0, 3.0, 4.0]));
        let d = t.constant_from(2, 2, &[1.0, -0.0, 3.0, 4.0]).unwrap();
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(t.value(c)), bits(t.value(d)));
        assert_eq!(c.shape(), (2, 2));
    }

    #[test]
    fn keyed_indices_are_reused_by_the_next_tape_only_under_the_same_key() {
        let store = ParamStore::new();
        let mut ws = Workspace::new();
        let mut fills = 0;
        let mut pass = |ws: &mut Workspace, key: &[usize], bound: usize, entries: &[u32]| {
            let mut t = Tape::no_grad(&store, ws);
            let plain = t.index(&[0], 1).unwrap();
            let r = t.index_keyed(key, bound, |buf| {
                fills += 1;
                buf.extend_from_slice(entries)
            });
            assert_eq!(t.idx_entries(plain), [0]);
            r.map(|i| (t.idx_entries(i).to_vec(), i.bound()))
        };
        assert_eq!(pass(&mut ws, &[7, 1], 3, &[2, 0]).unwrap(), (vec![2, 0], 3));
        // Same key and bound: the stored array, without filling.
        assert_eq!(pass(&mut ws, &[7, 1], 3, &[9]).unwrap(), (vec![2, 0], 3));
        // Another key or bound: filled anew (and checked).
        assert_eq!(pass(&mut ws, &[7, 2], 3, &[1]).unwrap(), (vec![1], 3));
        assert_eq!(pass(&mut ws, &[7, 2], 4, &[3]).unwrap(), (vec![3], 4));
        assert!(pass(&mut ws, &[8], 2, &[0, 5]).is_err());
        // A failed fill leaves no key behind.
        assert_eq!(pass(&mut ws, &[8], 2, &[1]).unwrap(), (vec![1], 2));
        assert_eq!(fills, 5);
    }

    #[test]
    fn a_detached_parameter_reads_the_store_and_takes_no_gradient() {
        let mut store = ParamStore::new();
        let w = store.add("w", rand_t(3, 2, -1.0, 1.0, 4)).unwrap();
        let x = rand_t(4, 3, -1.0, 1.0, 5);
        let mut ws = Workspace::new();
        let mut grads = Gradients::new(&store);
        let mut t = Tape::new(&store, &mut ws);
        let wd = t.param_detached(w);
        assert_eq!(t.value(wd), store.get(w).data());
        let xv = t.variable(&x);
        let y = t.matmul(xv, wd).unwrap();
        let loss = t.sum(y).unwrap();
        t.backward(loss, &mut grads).unwrap();
        assert!(grads.get(w).data().iter().all(|&g| g == 0.0));
        assert!(t.grad(xv).is_some());
    }

    #[test]
    fn borrowed_constants_past_the_limit_are_copied_and_bad_lengths_are_errors() {
        let store = ParamStore::new();
        let mut ws = Workspace::new();
        let xs: Vec<_> = (0..MAX_LENT + 3)
            .map(|i| rand_t(2, 3, -1.0, 1.0, i as u64))
            .collect();
        let mut t = Tape::no_grad(&store, &mut ws);
        let vars: Vec<_> = xs.iter().map(|x| t.constant_ref(x)).collect();
        for (v, x) in vars.iter().zip(&xs) {
            assert_eq!(t.value(*v), x.data());
        }
        assert_eq!(t.n_lent, MAX_LENT);
        t.release(vars[0]);
        assert_eq!(t.value(vars[1]), xs[1].data());
        let err = t.constant_ref_from(2, 2, &[0.0; 3][..]).unwrap_err();
        assert!(err.to_string().contains("constant_ref_from"), "{err}");
    }
}
