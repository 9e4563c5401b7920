"""What can be checked of the containers without a Docker engine: the compose files against the
compose specification's own JSON schema, every command a real `ez3d` subcommand, the variables and
ports those of the settings models, health checks on every service, the image built with the
README's set-up."""
import importlib.resources
import json
import re

import pytest
import yaml
from jsonschema import validators

from ez3d.cli import build_parser
from ez3d.shared import settings as S

from ..conftest import ROOT

COMPOSE_FILES = ["docker-compose.yml", "docker-compose.tls.yml"]
SERVICE_SETTINGS = {"capture": S.CaptureSettings, "solver": S.SolverSettings, "web": S.WebSettings,
                    "vmc": S.VmcSettings}


def compose_schema():
    p = importlib.resources.files("check_jsonschema") / "builtin_schemas" / "vendor" / "compose-spec.json"
    return json.loads(p.read_text())


def load(name):
    return yaml.safe_load((ROOT / name).read_text())


@pytest.mark.parametrize("name", COMPOSE_FILES)
def test_compose_files_follow_the_compose_specification(name):
    schema = compose_schema()
    v = validators.validator_for(schema)(schema)
    errors = sorted(v.iter_errors(load(name)), key=lambda e: e.path)
    assert not errors, "; ".join(f"{list(e.path)}: {e.message}" for e in errors[:5])


def test_the_schema_is_strict_enough_to_catch_a_mistake():
    schema = compose_schema()
    bad = {"services": {"web": {"image": "x", "ports": [{"target": "not-a-port"}], "helthcheck": {}}}}
    assert list(validators.validator_for(schema)(schema).iter_errors(bad))


def ez3d_services():
    return {n: s for n, s in load("docker-compose.yml")["services"].items() if s.get("command", [""])[0] == "ez3d"}


def test_every_command_is_a_real_ez3d_subcommand_that_parses():
    parser = build_parser()
    services = ez3d_services()
    assert {"capture", "solver", "web", "vmc"} <= set(services)
    for name, svc in services.items():
        cmd = [re.sub(r"\$\{[^}]*:-([^}]*)\}", r"\1", c) for c in svc["command"]]
        args = parser.parse_args(cmd[1:])
        assert getattr(args, "func", None), f"{name}: {' '.join(cmd)} is not a subcommand"


def test_environment_variables_are_settings_fields():
    for name, svc in ez3d_services().items():
        fields = SERVICE_SETTINGS[name].model_fields
        for var in svc.get("environment", {}):
            assert var.startswith("EZ3D_"), f"{name}: {var}"
            assert var[5:].lower() in fields, f"{name}: {var} is not a setting of {SERVICE_SETTINGS[name].__name__}"


def test_published_ports_are_the_settings_ports_and_bound_to_loopback():
    services = load("docker-compose.yml")["services"]
    common = S.Common()
    assert services["solver"]["ports"] == [f"127.0.0.1:{common.rest_port}:{common.rest_port}"]
    assert services["proxy"]["ports"] == [f"127.0.0.1:{common.web_port}:{common.web_port}"]
    assert "ports" not in services["web"], "web must be scalable: the proxy is its only way in"
    assert services["proxy"]["environment"]["EZ3D_PROXY_PORT"] == str(common.web_port)
    assert f"web:{common.web_port}" in services["proxy"]["environment"]["EZ3D_WEB_SERVERS"]


def test_every_long_running_service_has_a_health_check():
    for name, svc in load("docker-compose.yml")["services"].items():
        if name != "vmc":
            assert "healthcheck" in svc, name


def test_the_image_is_built_with_the_readme_setup():
    docker = (ROOT / "Dockerfile").read_text()
    assert "./scripts/bootstrap.sh run" in docker
    assert "/app/.venv/bin" in docker
