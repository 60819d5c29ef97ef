//! The morphology-independent local dynamics basis, Eq. (local_basis):
//! `B_{t,i} = b_θ(z_{t,i}, Agg_{j∈N(i)}[q, q̇, a]_{ij}, type_i)`.
//!
//! The kernel is shared by every body of every morphology. Its only regular input is
//! [`DynamicEdges`] plus the body tokens; the aggregation is the sum of incident joint-edge
//! features. The `leak_static_into_basis` ablation (a negative control) is the one explicit
//! exception: [`LocalBasis::forward_leaky`] additionally concatenates static node attributes.

use crate::config::WmConfig;
use crate::error::{Result, input_err};
use crate::graph_input::{DynamicEdges, StaticInput};
use crate::nn::Mlp;
use graphop_tensor::{Module, ParamId, ParamStore, Tape, Var};
use rand::Rng;

/// b_θ of Eq. (local_basis).
#[derive(Clone, Debug)]
pub struct LocalBasis {
    mlp: Mlp,
    leaky: bool,
}

impl LocalBasis {
    /// Registers `{name}.*`: MLP `[d + 3 + body_types (+ node_static if leaky)] → hidden → d`.
    pub fn new<R: Rng + ?Sized>(
        store: &mut ParamStore,
        name: &str,
        cfg: &WmConfig,
        rng: &mut R,
    ) -> Result<Self> {
        let leaky = cfg.ablation.leak_static_into_basis;
        let din = cfg.latent_dim
            + cfg.dims.edge_dynamic
            + cfg.dims.body_types
            + if leaky { cfg.dims.node_static } else { 0 };
        Ok(Self {
            mlp: Mlp::new(
                store,
                name,
                din,
                &[cfg.hidden_dim],
                cfg.latent_dim,
                cfg.init_std,
                rng,
            )?,
            leaky,
        })
    }

    /// Whether this basis was built for the leak ablation.
    pub fn is_leaky(&self) -> bool {
        self.leaky
    }

    fn inputs(tape: &mut Tape<'_>, z: Var, x: &DynamicEdges) -> Result<Vec<Var>> {
        let topo = *x.topology();
        let ef = x.edge_features();
        let both = tape.concat_rows(&[ef, ef])?;
        let agg = tape.segment_sum(both, topo.incident)?;
        Ok(vec![z, agg, topo.node_type])
    }

    /// The unnormalized basis B (G·N × d) from the body tokens `z` and the dynamic input.
    /// Errors on a basis built for the leak ablation (use [`LocalBasis::forward_leaky`]).
    pub fn forward(&self, tape: &mut Tape<'_>, z: Var, x: &DynamicEdges) -> Result<Var> {
        if self.leaky {
            return Err(input_err(
                "local basis",
                "built with leak_static_into_basis: call forward_leaky with the static attributes",
            ));
        }
        let parts = Self::inputs(tape, z, x)?;
        let inp = tape.concat_cols(&parts)?;
        self.mlp.forward(tape, inp)
    }

    /// Negative control of the `leak_static_into_basis` ablation: the basis also reads the
    /// static node attributes p^v. Errors on a basis built without the ablation.
    pub fn forward_leaky(
        &self,
        tape: &mut Tape<'_>,
        z: Var,
        x: &DynamicEdges,
        leak: &StaticInput,
    ) -> Result<Var> {
        if !self.leaky {
            return Err(input_err(
                "local basis",
                "static attributes offered to a basis built without leak_static_into_basis",
            ));
        }
        let mut parts = Self::inputs(tape, z, x)?;
        parts.push(leak.node_attributes());
        let inp = tape.concat_cols(&parts)?;
        self.mlp.forward(tape, inp)
    }
}

impl Module for LocalBasis {
    fn collect_params(&self, out: &mut Vec<ParamId>) {
        self.mlp.collect_params(out);
    }
}

#[cfg(test)]
mod tests {
    use crate::config::WmConfig;
    use crate::model::GraphOpWm;
    use crate::testutil::{HostBatch, uniform};
    use graphop_tensor::{Tape, Tensor, Workspace};

    /// One transition on `batch`; returns (B̄, dense A, Ẑ').
    fn run(model: &GraphOpWm, batch: &HostBatch) -> (Tensor, Tensor, Tensor) {
        let cfg = model.config().clone();
        let mut ws = Workspace::new();
        let mut tape = Tape::no_grad(model.params(), &mut ws);
        let (topo, dynamic, statics) = batch.register(&mut tape, &cfg);
        let z = model.encode_tokens(&mut tape, &dynamic).unwrap();
        let f = model.operator_factors(&mut tape, &statics).unwrap();
        let leak = cfg.ablation.leak_static_into_basis.then_some(&statics);
        let t = model
            .transition(&mut tape, z, &dynamic.edges(), &f, leak)
            .unwrap();
        let a = t.operator.dense(&mut tape, &topo).unwrap();
        (
            tape.to_tensor(t.b_bar),
            tape.to_tensor(a),
            tape.to_tensor(t.z_next),
        )
    }

    #[test]
    fn basis_is_bit_identical_when_static_attributes_change_while_the_operator_changes() {
        let cfg = WmConfig::tiny();
        let model = GraphOpWm::new(cfg.clone(), 7).unwrap();
        let a = HostBatch::hopper(&cfg, 3, 11);
        let mut b = HostBatch::hopper(&cfg, 3, 11);
        b.node_p = uniform(b.node_p.rows(), b.node_p.cols(), 99);
        b.edge_p = uniform(b.edge_p.rows(), b.edge_p.cols(), 98);
        let (ba, aa, za) = run(&model, &a);
        let (bb, ab, zb) = run(&model, &b);
        let bits = |t: &Tensor| t.data().iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(
            bits(&ba),
            bits(&bb),
            "the basis must not see static attributes"
        );
        let da = aa
            .data()
            .iter()
            .zip(ab.data())
            .map(|(x, y)| (x - y).abs())
            .fold(0.0f32, f32::max);
        assert!(
            da > 1e-4,
            "the operator must change with the static attributes (max diff {da})"
        );
        assert_ne!(za, zb, "so the transition changes");
    }

    #[test]
    fn leak_ablation_really_reaches_the_basis() {
        let mut cfg = WmConfig::tiny();
        cfg.ablation.leak_static_into_basis = true;
        let model = GraphOpWm::new(cfg.clone(), 7).unwrap();
        let a = HostBatch::hopper(&cfg, 3, 11);
        let mut b = HostBatch::hopper(&cfg, 3, 11);
        b.node_p = uniform(b.node_p.rows(), b.node_p.cols(), 99);
        let (ba, _, _) = run(&model, &a);
        let (bb, _, _) = run(&model, &b);
        let d = ba
            .data()
            .iter()
            .zip(bb.data())
            .map(|(x, y)| (x - y).abs())
            .fold(0.0f32, f32::max);
        assert!(
            d > 1e-3,
            "with the leak the basis must depend on p^v (max diff {d})"
        );
    }

    #[test]
    fn basis_refuses_the_wrong_input_path() {
        let cfg = WmConfig::tiny();
        let model = GraphOpWm::new(cfg.clone(), 1).unwrap();
        let batch = HostBatch::hopper(&cfg, 1, 3);
        let mut ws = Workspace::new();
        let mut tape = Tape::no_grad(model.params(), &mut ws);
        let (_, dynamic, statics) = batch.register(&mut tape, &cfg);
        let z = model.encode_tokens(&mut tape, &dynamic).unwrap();
        let err = model
            .basis
            .forward_leaky(&mut tape, z, &dynamic.edges(), &statics)
            .unwrap_err();
        assert!(
            err.to_string().contains("without leak_static_into_basis"),
            "{err}"
        );
        assert!(
            model
                .basis_bar(&mut tape, z, &dynamic.edges(), Some(&statics))
                .is_err()
        );
    }
}
