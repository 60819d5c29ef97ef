//! MJCF as a typed tree: parsing with quick-xml, MuJoCo default resolution, deterministic morphology edits, writing back.
