//! Applies morphology edits to an MJCF file and prints the edited model.
//!
//! `cargo run -p graphop-mjcf --example edit_model -- data/models/hopper.xml link_length=foot:1.25 torso_mass:0.75`
//!
//! Each edit is `quantity[=body,body,...]:factor` with quantity one of `link_length`,
//! `link_mass`, `torso_mass`, `joint_damping`, `actuator_gear`. The compiled masses and
//! principal inertias this crate computes for the edited model go to stderr.

use graphop_mjcf::body_mass_properties;
use graphop_mjcf::{Edit, Mjcf, Quantity, apply};

fn parse_edit(arg: &str) -> Result<Edit, String> {
    let (head, factor) = arg
        .rsplit_once(':')
        .ok_or_else(|| format!("`{arg}`: expected quantity[=bodies]:factor"))?;
    let factor: f64 = factor
        .parse()
        .map_err(|_| format!("`{arg}`: factor is not a number"))?;
    let (quantity, bodies) = head.split_once('=').unwrap_or((head, ""));
    let quantity =
        Quantity::from_name(quantity).ok_or_else(|| format!("unknown quantity `{quantity}`"))?;
    let bodies = bodies
        .split(',')
        .filter(|b| !b.is_empty())
        .map(str::to_string)
        .collect();
    Ok(Edit {
        quantity,
        bodies,
        factor,
    })
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let path = args
        .next()
        .ok_or("usage: edit_model <model.xml> [edit ...]")?;
    let edits = args
        .map(|a| parse_edit(&a))
        .collect::<Result<Vec<_>, _>>()?;
    let model = Mjcf::parse_file(std::path::Path::new(&path))?;
    let edited = apply(&model, &edits)?;
    print!("{}", edited.to_mjcf_string());
    for p in body_mass_properties(&edited.resolve()?)? {
        eprintln!("{:?} {:?}", p.mass, p.inertia);
    }
    Ok(())
}
