from tests.sensors.synthetic import sensor_cache_dir  # noqa: F401  (session fixture: temporary sensor cache)
