//! Safe MuJoCo 2.2.2 model/data wrappers and the gymnasium-v5 locomotion environments.
