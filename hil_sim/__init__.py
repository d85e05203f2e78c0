"""Hardware-in-the-loop simulator: plays vehicle, traffic, sensors and planner on the CAN bus."""
