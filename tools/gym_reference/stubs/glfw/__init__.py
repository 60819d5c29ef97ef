"""Empty stand-in: gymnasium imports glfw for on-screen rendering, which is not used here."""
