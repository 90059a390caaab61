"""The simulated vessel (the sensors service's default driver): kinematics, LOS guidance,
sensor error models and degradation, all pure; ``driver.py`` runs them live over Zenoh."""
