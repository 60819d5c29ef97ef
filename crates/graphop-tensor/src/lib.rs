//! Dense f32 tensors and reverse-mode autodiff on faer for small packed-graph workloads.
