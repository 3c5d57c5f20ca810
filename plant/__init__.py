"""The robot side: driver interface, MuJoCo and mock drivers, and the plant process."""
