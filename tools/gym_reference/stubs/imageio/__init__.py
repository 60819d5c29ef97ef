"""Empty stand-in: gymnasium imports imageio for video output, which is not used here."""
