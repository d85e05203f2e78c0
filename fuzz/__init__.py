"""Coverage-guided fuzzing harnesses (atheris) for the untrusted inputs: CAN frames, config, road maps."""
