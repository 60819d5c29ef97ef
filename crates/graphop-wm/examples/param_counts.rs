//! Prints the trained parameter count of every model at the `ref` sizes on graphop-morph's
//! feature widths, for Hopper (N = 4, 3 actuators) and HalfCheetah (N = 7, 6 actuators).
//!
//! `cargo run --release -p graphop-wm --example param_counts`

use graphop_morph::{EDGE_STATIC_DIM, NODE_STATIC_DIM};
use graphop_wm::baselines::{GnnWm, MlpWm, MlpWmConfig};
use graphop_wm::{GraphOpWm, WmConfig, WorldModel};

fn main() -> Result<(), graphop_wm::WmError> {
    let cfg = WmConfig::reference_on_schema(4);
    let graphop = GraphOpWm::new(cfg.clone(), 0)?;
    let gnn = GnnWm::new(cfg.clone(), 0)?;
    println!("graphop (any family): {}", graphop.num_parameters());
    println!("gnn (any family): {}", gnn.num_parameters());
    for (family, n, e) in [("hopper", 4, 3), ("half_cheetah", 7, 6)] {
        let obs = cfg.observation_dim(e);
        let context = n * NODE_STATIC_DIM + e * EDGE_STATIC_DIM;
        let mlp = MlpWm::new(MlpWmConfig::for_family(obs, e, 0), 0)?;
        let ctx = MlpWm::new(MlpWmConfig::for_family(obs, e, context), 0)?;
        println!("mlp ({family}): {}", mlp.num_parameters());
        println!("mlp-context ({family}): {}", ctx.num_parameters());
    }
    Ok(())
}
