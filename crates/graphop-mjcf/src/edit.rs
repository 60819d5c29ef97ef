//! Deterministic morphology edits (placeholder while the parser lands).
