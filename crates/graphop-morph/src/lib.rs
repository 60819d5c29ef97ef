//! Morphology graphs of MJCF models: body nodes, joint and actuator edges, static attributes, feature schema, packed batches.
