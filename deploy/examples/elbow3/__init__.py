"""A worked example: a musclenet driver for a hypothetical 1-DOF elbow with 3 muscles."""
