//! Links the system MuJoCo library (Debian's `libmujoco-dev`, version 2.2.2).
fn main() {
    println!("cargo:rustc-link-lib=dylib=mujoco");
}
