"""pytest configuration of the plant model tests."""


def pytest_configure(config):
    config.addinivalue_line("markers", "slow: long-running reference comparison (Radau)")
