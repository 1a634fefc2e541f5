"""Bimanual manipulation on robosuite: two Panda arms, 64x64x3 agent cameras, five sequential goals."""

TASKS = ("lift-barrier", "place-food")
