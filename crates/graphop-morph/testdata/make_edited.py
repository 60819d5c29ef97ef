"""Regenerates testdata/edited/*.json: MuJoCo's compiled arrays of edited canonical models.

Each case applies edits with graphop-mjcf (the `edit_model` example), compiles the written
MJCF with MuJoCo (python bindings; compiled arrays are identical to Debian's 2.2.2) and
stores the edits together with body_mass, body_inertia, body_pos and qpos0, so that the Rust
tests can check masses and inertias recomputed from edited geometry without Python.

Run from the workspace root:  python3 crates/graphop-morph/testdata/make_edited.py
"""
import json
import subprocess

import mujoco

CASES = {
    "hopper_composition": ("hopper", ["link_length=thigh,leg,foot:1.25", "link_mass=foot:1.35",
                                      "torso_mass:0.75", "joint_damping=thigh,leg,foot:1.4",
                                      "actuator_gear=thigh,leg,foot:0.7"]),
    "hopper_short_light": ("hopper", ["link_length=leg:0.6", "link_mass=thigh,leg:0.5"]),
    "walker2d_left_long": ("walker2d", ["link_length=thigh_left,leg_left,foot_left:1.4",
                                        "torso_mass:1.3", "link_mass=thigh,leg,foot:0.7"]),
    "half_cheetah_mixed": ("half_cheetah", ["link_length=bthigh,bshin,bfoot,fthigh,fshin,ffoot:0.8",
                                            "link_mass=bfoot,ffoot:1.35", "torso_mass:1.2",
                                            "actuator_gear=bfoot,ffoot:1.25"]),
}

for case, (model, edits) in CASES.items():
    xml = subprocess.run(
        ["cargo", "run", "-q", "-p", "graphop-mjcf", "--example", "edit_model", "--",
         f"data/models/{model}.xml", *edits],
        check=True, capture_output=True, text=True).stdout
    m = mujoco.MjModel.from_xml_string(xml)
    out = {
        "model": model,
        "edits": edits,
        "mujoco": mujoco.__version__,
        "body_mass": m.body_mass.tolist(),
        "body_inertia": m.body_inertia.flatten().tolist(),
        "body_pos": m.body_pos.flatten().tolist(),
        "qpos0": m.qpos0.tolist(),
        "dof_damping": m.dof_damping.tolist(),
        "actuator_gear": m.actuator_gear[:, 0].tolist(),
    }
    with open(f"crates/graphop-morph/testdata/edited/{case}.json", "w") as f:
        json.dump(out, f, indent=1)
    print(case, "ok")
