"""Physics back-ends (PyBullet), worlds and sensor models. Only this package imports a simulator."""
