"""deploy/compose.yaml cannot be started here (no Docker engine): these checks hold it to what
docs/deploy.md promises, so that a renamed setting or a stray volume fails the suite."""

from __future__ import annotations

import re
from pathlib import Path

import yaml

from app.config import Settings

ROOT = Path(__file__).resolve().parent.parent
COMPOSE = ROOT / "deploy" / "compose.yaml"


def compose() -> dict:
    return yaml.safe_load(COMPOSE.read_text())


def test_every_aogplan_variable_in_the_compose_file_is_a_setting() -> None:
    names = set(re.findall(r"\bAOGPLAN_([A-Z_]+)\b", COMPOSE.read_text()))
    assert names, "the compose file names no AOGPLAN_ setting"
    unknown = {name for name in names if name.lower() not in Settings.model_fields}
    assert unknown == set(), f"not settings of app/config.py: {sorted(unknown)}"


def test_only_postgresql_keeps_state() -> None:
    services = compose()["services"]
    assert set(compose()["volumes"]) == {"pgdata"}
    with_volumes = {name: s["volumes"] for name, s in services.items() if s.get("volumes")}
    assert with_volumes == {
        "postgres": ["pgdata:/var/lib/postgresql/data"],
        "proxy": ["./nginx.conf:/etc/nginx/conf.d/default.conf:ro"],  # a read-only config file
    }
    assert (COMPOSE.parent / "nginx.conf").is_file()
    dockerfile = (ROOT / "Dockerfile").read_text().splitlines()
    assert not [line for line in dockerfile if line.startswith("VOLUME")]  # no anonymous ones


def test_the_replicas_share_one_database_and_secret_and_trust_only_the_proxy() -> None:
    services = compose()["services"]
    app_services = ("init", "web", "worker")
    for name in app_services:
        environment = services[name]["environment"]
        assert environment["AOGPLAN_DATABASE_URL"].startswith("postgresql+psycopg://"), name
        assert "@postgres:5432/" in environment["AOGPLAN_DATABASE_URL"], name
        assert environment["AOGPLAN_SECRET_KEY"].startswith("${AOGPLAN_SECRET_KEY:?"), name
    assert services["web"]["deploy"]["replicas"] == 2
    assert services["worker"]["deploy"]["replicas"] == 2
    web = services["web"]["environment"]
    assert web["AOGPLAN_WORKER_IN_PROCESS"] == "false"
    proxy_address = services["proxy"]["networks"]["backend"]["ipv4_address"]
    assert web["AOGPLAN_TRUSTED_PROXIES"] == proxy_address
    settings = Settings(
        environment="test", trusted_proxies=web["AOGPLAN_TRUSTED_PROXIES"], database_url="x"
    )
    assert settings.trusted_proxies == proxy_address
    # The nginx config overwrites X-Forwarded-For: a client cannot prepend an address.
    nginx = (COMPOSE.parent / "nginx.conf").read_text()
    assert "proxy_set_header X-Forwarded-For $remote_addr;" in nginx
    assert "proxy_set_header X-Forwarded-Proto $scheme;" in nginx
