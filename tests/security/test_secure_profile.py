"""The secure profile's pieces without a network: the Zenoh configuration passthrough, the
certificates, the access-control rules against the key scheme, the site manifest."""

from __future__ import annotations

import argparse
import json
import subprocess
from pathlib import Path

import pytest
import zenoh

from commcp_apps.deploy.acl import access_control
from commcp_apps.deploy.certs import make_all
from commcp_apps.deploy.site import host_specs, load_site, run_config
from commcp_apps.router import router_config
from commcp_runtime import keys
from commcp_runtime.bus import BusConfig
from commcp_runtime.command import config_from_args
from commcp_runtime.config import load_config
from commcp_runtime.errors import CommCPError


def get(conf: zenoh.Config, key: str) -> object:
    return json.loads(conf.get_json(key))


def test_the_file_is_the_base_and_the_runs_bus_settings_are_written_over_it(tmp_path: Path) -> None:
    path = tmp_path / "z.json5"
    path.write_text(
        '// comment\n{ mode: "router", connect: { endpoints: ["tcp/1.2.3.4:1"] },\n'
        '  transport: { link: { tls: { root_ca_certificate: "ca.pem", enable_mtls: true } } } }'
    )
    conf = BusConfig(mode="client", connect=("tls/127.0.0.1:7447",), zenoh_config=str(path)).to_zenoh()
    assert get(conf, "mode") == "client" and get(conf, "connect/endpoints") == ["tls/127.0.0.1:7447"]
    assert get(conf, "transport/link/tls/enable_mtls") is True
    assert get(conf, "transport/link/tls/root_ca_certificate") == str(tmp_path / "ca.pem")  # relative to the file


def test_every_process_takes_zenoh_config_as_a_flag_and_a_key(tmp_path: Path) -> None:
    path = tmp_path / "z.json5"
    path.write_text("{}")
    args = argparse.Namespace(config=None, zenoh_config=str(path), connect=None, listen=None, mode=None)
    assert config_from_args(args, []).bus.zenoh_config == str(path)
    assert load_config(overrides=[f"bus.zenoh_config={path}"]).bus.zenoh_config == str(path)


@pytest.mark.parametrize(
    ("text", "problem"), [(None, "no such file"), ("{ mode: ", "not a Zenoh configuration"), ("dir", "is a directory")]
)
def test_a_bad_zenoh_configuration_is_one_line_naming_the_file(tmp_path: Path, text: str | None, problem: str) -> None:
    path = tmp_path / "z.json5"
    if text == "dir":
        path.mkdir()
    elif text is not None:
        path.write_text(text)
    with pytest.raises(CommCPError, match=problem) as err:
        BusConfig(zenoh_config=str(path)).to_zenoh()
    assert str(path) in str(err.value) and "\n" not in str(err.value)


def test_the_router_takes_its_endpoints_from_flags_else_from_its_file(tmp_path: Path) -> None:
    path = tmp_path / "router.json5"
    path.write_text('{ mode: "router", listen: { endpoints: ["tls/0.0.0.0:7447"] } }')
    from_file = router_config(argparse.Namespace(listen=None, connect=None, config=str(path), zenoh_config=None))
    assert from_file.listen == ("tls/0.0.0.0:7447",) and from_file.zenoh_config == str(path)
    flags = router_config(
        argparse.Namespace(listen=["tcp/127.0.0.1:9"], connect=None, config=str(path), zenoh_config=None)
    )
    assert flags.listen == ("tcp/127.0.0.1:9",)
    plain = router_config(argparse.Namespace(listen=None, connect=None, config=None, zenoh_config=None))
    assert plain.listen == ("tcp/127.0.0.1:7447",) and plain.zenoh_config == ""


def test_certificates_name_their_identity_and_the_router_hosts(tmp_path: Path) -> None:
    names = make_all(tmp_path, 2, ["10.0.0.1", "router.example"], ["tls/0.0.0.0:7447"])
    assert names == ["router", "sim", "worker", "r0", "r1"]
    for name in names:
        text = subprocess.run(
            ["openssl", "x509", "-in", str(tmp_path / f"{name}.pem"), "-noout", "-subject", "-ext", "subjectAltName"],
            capture_output=True, text=True, check=True,
        ).stdout  # fmt: skip
        assert f"CN = {name}" in text or f"CN={name}" in text
        assert "IP Address:10.0.0.1" in text and "DNS:router.example" in text
        verify = subprocess.run(
            ["openssl", "verify", "-CAfile", str(tmp_path / "ca.pem"), str(tmp_path / f"{name}.pem")],
            capture_output=True, text=True, check=False,
        )  # fmt: skip
        assert verify.returncode == 0, verify.stderr
        assert (tmp_path / f"{name}.key").stat().st_mode & 0o077 == 0
    router = zenoh.Config.from_file(str(tmp_path / "router.json5"))
    assert get(router, "access_control/default_permission") == "deny"
    r0 = BusConfig(mode="client", connect=("tls/x:1",), zenoh_config=str(tmp_path / "r0.json5")).to_zenoh()
    assert get(r0, "transport/link/tls/connect_certificate") == str(tmp_path / "r0.pem")


def allowed(acl: dict[str, object], subject: str, message: str, flow: str, key: str) -> bool:
    rules = {r["id"]: r for r in acl["rules"]}  # type: ignore[attr-defined]
    for policy in acl["policies"]:  # type: ignore[attr-defined]
        if subject not in policy["subjects"]:
            continue
        for rid in policy["rules"]:
            rule = rules[rid]
            fits = message in rule["messages"] and flow in rule["flows"]
            if fits and any(zenoh.KeyExpr(k).includes(zenoh.KeyExpr(key)) for k in rule["key_exprs"]):
                return True
    return False


def test_the_access_control_follows_the_key_scheme() -> None:
    acl = access_control(["r0", "r1"])
    run = "site-run-1"
    for topic in keys.ROBOT_TOPICS:
        to = "r1" if topic in keys.DIRECT_TOPICS else None
        assert allowed(acl, "r0", "put", "ingress", keys.robot_topic(run, "r0", topic, to))
        assert not allowed(acl, "r1", "put", "ingress", keys.robot_topic(run, "r0", topic, to))
        assert allowed(acl, "r1", "put", "egress", keys.robot_topic(run, "r0", topic, to))  # partners hear it
    for topic in keys.DIRECT_TOPICS:  # what is addressed to r1 reaches r1 (and the sim's record) only
        assert not allowed(acl, "r0", "put", "egress", keys.robot_topic(run, "r1", topic, "r1"))
        assert not allowed(acl, "r0", "declare_subscriber", "ingress", keys.robot_topic(run, "r1", topic, "r1"))
        assert allowed(acl, "sim", "put", "egress", keys.robot_topic(run, "r0", topic, "r1"))
    assert allowed(acl, "r0", "query", "ingress", keys.sim_step(run, "r0"))
    for own in (keys.sim_step, keys.sim_rejoin, keys.sim_view):
        assert not allowed(acl, "r1", "query", "ingress", own(run, "r0"))
    assert not allowed(acl, "r1", "query", "ingress", f"{keys.run_prefix(run)}/sim/robot/*/step")
    for history in (keys.robot_history, keys.sim_history):  # a robot asks a history only as itself
        assert allowed(acl, "r1", "query", "ingress", history(run, "r0", "r1"))
        assert not allowed(acl, "r1", "query", "ingress", history(run, "r0", "r2"))
        assert not allowed(acl, "r1", "query", "ingress", history(run, "r0", keys.RECORD_ASKER))
    assert allowed(acl, "sim", "query", "ingress", keys.robot_history(run, "r0", keys.RECORD_ASKER))
    assert allowed(acl, "r0", "declare_queryable", "ingress", keys.robot_history_all(run, "r0"))
    assert not allowed(acl, "r1", "declare_queryable", "ingress", keys.robot_history_all(run, "r0"))
    assert allowed(acl, "r1", "query", "ingress", keys.infer_replica("oracle", "choice", "w-0"))
    assert allowed(acl, "r0", "liveliness_token", "ingress", keys.alive_robot(run, "r0"))
    assert not allowed(acl, "r1", "liveliness_token", "ingress", keys.alive_robot(run, "r0"))
    for rid in ("r0", "r1", "worker"):
        assert not allowed(acl, rid, "declare_queryable", "ingress", keys.sim_step(run, "r0"))
        assert not allowed(acl, rid, "put", "ingress", keys.results(run))
    assert allowed(acl, "sim", "declare_queryable", "ingress", keys.sim_step(run, "r0"))
    assert allowed(acl, "sim", "put", "ingress", keys.results(run))
    assert allowed(acl, "worker", "declare_queryable", "ingress", keys.infer("oracle", "choice"))
    assert not allowed(acl, "r0", "declare_queryable", "ingress", keys.infer("oracle", "choice"))
    assert not allowed(acl, "sim", "put", "ingress", keys.robot_topic(run, "r0", "answer", "r1"))


def test_a_robot_may_not_take_a_services_name() -> None:
    for name in ("sim", "worker"):
        with pytest.raises(CommCPError, match="service"):
            access_control(["r0", name])


def test_the_shipped_acl_is_what_deploy_acl_writes() -> None:
    text = (Path(__file__).resolve().parents[2] / "deploy/zenoh-acl.json5").read_text()
    body = "\n".join(line for line in text.splitlines() if not line.startswith("//"))
    assert json.loads(body) == {"access_control": access_control(["r0", "r1"])}


def test_the_shipped_manifest_places_every_process(tmp_path: Path) -> None:
    site = load_site(Path(__file__).resolve().parents[2] / "deploy/site.toml")
    assert site.hosts == {"a": ("router", "sim", "r0"), "b": ("worker", "r1")}
    specs = host_specs(site, "b", run_config(site))
    assert [s.name for s in specs][-1] == "r1"
    r1 = specs[-1].argv
    assert r1[r1.index("--zenoh-config") + 1].endswith("deploy/certs/r1.json5") and "client" in r1


SITE = '[site]\nrun = "x"\nrobots = 2\nrouter = "tcp/a:1"\n'


@pytest.mark.parametrize(
    ("body", "problem"),
    [
        ("", "needs [hosts.<name>]"),
        ('[hosts.a]\nprocesses = ["router", "sim", "worker", "r0"]\n', "no host runs r1"),
        ('[hosts.a]\nprocesses = ["router", "sim", "worker", "r0", "r1", "r7"]\n', "unknown process 'r7'"),
        (
            '[hosts.a]\nprocesses = ["router", "sim", "worker", "r0", "r1"]\n[hosts.b]\nprocesses = ["r0"]\n',
            "r0 runs on both a and b",
        ),
        ("[site\n", "site.toml"),
    ],
)  # fmt: skip
def test_a_bad_manifest_is_one_line_naming_it(tmp_path: Path, body: str, problem: str) -> None:
    path = tmp_path / "site.toml"
    path.write_text(body if body.startswith("[site\n") else SITE + body)
    with pytest.raises(CommCPError, match=problem.replace("[", r"\[").replace(".", r"\.")) as err:
        load_site(path)
    assert str(path) in str(err.value)


def test_up_hands_its_zenoh_configuration_to_every_child(tmp_path: Path) -> None:
    from commcp_apps.up import process_specs

    path = tmp_path / "z.json5"
    path.write_text("{}")
    cfg = load_config(overrides=[f"bus.zenoh_config={path}", "robots.count=2"])
    specs = process_specs(cfg, "unixsock-stream/x/hub.sock")
    assert {s.name for s in specs} >= {"sim", "r0", "r1"} and any(s.name.startswith("worker") for s in specs)
    for spec in specs:
        argv = " ".join(spec.argv)
        assert f"bus.zenoh_config={path}" in argv or f"--zenoh-config {path}" in argv, spec.name
