"""musclenet's processes (limb, posture, recorder, launcher) and the pure reflex core."""
