//! The morphology-parameter splits of the GraphOp-WM benchmark, their datasets and metrics.
