//! GraphOp-WM: the graph-operator world model, its baselines and their training.
