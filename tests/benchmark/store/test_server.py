"""The team server's MLflow auth config, read back by MLflow's own reader (the server itself, with
PostgreSQL, is tested end to end in tests/reliability/test_server_auth.py and test_team_server.py)."""
import stat

import pytest

from benchmark.errors import UsageError
from benchmark.store.server import ADMIN, AUTH_CACHE_S, write_auth_config


def test_mlflow_reads_our_permission_admin_user_store_and_password_cache(tmp_path, monkeypatch):
    from mlflow.server.auth.config import read_auth_config

    path = write_auth_config(tmp_path, "READ")
    monkeypatch.setenv("MLFLOW_AUTH_CONFIG_PATH", str(path))
    monkeypatch.delenv("MLFLOW_AUTH_ADMIN_USERNAME", raising=False)
    config = read_auth_config()
    assert config.default_permission == "READ" and config.admin_username == ADMIN
    assert config.database_uri == f"sqlite:///{tmp_path / 'auth.db'}"
    assert config.auth_cache_ttl_seconds == AUTH_CACHE_S > 0, "a checked password is not hashed again every request"
    assert stat.S_IMODE(path.stat().st_mode) == 0o600


def test_an_unknown_permission_is_a_usage_error_and_writes_nothing(tmp_path):
    with pytest.raises(UsageError, match="--default-permission"):
        write_auth_config(tmp_path, "ADMIN")
    assert list(tmp_path.iterdir()) == []
