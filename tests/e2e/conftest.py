"""End-to-end fixtures: prepared_env (the default stand-in and models) lives in tests/conftest.py,
shared with tests/multihost."""
