//! Raw bindings to Debian's MuJoCo 2.2.2 C library (libmujoco-dev).
