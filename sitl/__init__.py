"""The simulated waterjet boat, its water and its sensors, and its UDP link."""
