from __future__ import annotations

from pathlib import Path

import pytest

from commcp_runtime.bus import BusConfig
from commcp_runtime.config import RunConfig, load_config, to_dict, to_overrides
from commcp_runtime.errors import ConfigError


def test_defaults_are_valid() -> None:
    cfg = load_config()
    assert cfg == RunConfig()
    assert cfg.agent.tau1 == 1.0 and cfg.agent.tau2 == 10.0
    assert cfg.time.horizon(100.0) == pytest.approx(750.0)
    assert (cfg.conformal.eps1_a, cfg.conformal.eps1_b) == (0.4, 0.18)  # the paper's 0.6 and 0.82 quantiles


def test_toml_file_and_dotted_overrides(tmp_path: Path) -> None:
    path = tmp_path / "run.toml"
    path.write_text('run = "exp1"\n[agent]\nmethod = "mmfbe"\ntau2 = 4\n[time]\nmessage_rate = 2.0\n')
    cfg = load_config(path, ["--agent.tau2=10", "time.t_max=300", "bus.connect=tcp/127.0.0.1:1"])
    assert cfg.run == "exp1" and cfg.agent.method == "mmfbe"
    assert cfg.agent.tau2 == 10.0 and cfg.time.message_rate == 2.0 and cfg.time.t_max == 300.0
    assert cfg.bus.connect == ("tcp/127.0.0.1:1",)


def test_overrides_round_trip() -> None:
    cfg = load_config(None, ["agent.skip_analysis=true", "robots.count=3", "models.llm.backend=transformers"])
    assert load_config(None, to_overrides(cfg)) == cfg


def test_the_bus_section_is_what_the_bus_opens_with() -> None:
    """``[bus]`` is a BusConfig; its session-only options are no config keys (not read,
    not written back, not in records)."""
    cfg = load_config(None, ["bus.connect=tcp/127.0.0.1:1", "bus.connect_timeout_s=3"])
    assert isinstance(cfg.bus, BusConfig)
    assert cfg.bus == BusConfig(connect=("tcp/127.0.0.1:1",), connect_timeout_s=3.0)
    assert [o for o in to_overrides(cfg) if o.startswith("bus.")] == [
        "bus.mode=peer",
        "bus.listen=tcp/127.0.0.1:0",
        "bus.connect=tcp/127.0.0.1:1",
        "bus.connect_timeout_s=3.0",
        "bus.zenoh_config=",
    ]
    assert list(to_dict(cfg)["bus"]) == ["mode", "listen", "connect", "connect_timeout_s", "zenoh_config"]
    for key in ("shared_memory", "multicast"):
        known = "known: mode, listen, connect, connect_timeout_s, zenoh_config$"
        with pytest.raises(ConfigError, match=f"bus.{key}: unknown key.*{known}"):
            load_config(None, [f"bus.{key}=false"])


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("agent.tua2=1", r"agent.tua2: unknown key .*did you mean agent\.tau2"),
        ("robots.count=0", "robots.count"),
        ("robots.count=two", "robots.count: cannot read 'two' as int"),
        ("agent.eps2=1.5", "agent.eps2"),
        ("agent=3", "agent: is a section"),
        ("run=a/b", "run:"),
        ("time.mode=fast", "time.mode"),
        ("rerun.mode=save", "rerun.target"),
        ("nokey", "expected section.key=value"),
        ("conformal.eps1=0.2", r"conformal\.eps1: replaced by conformal\.eps1_a .* and conformal\.eps1_b"),
        ("conformal.eps1_a=0", r"conformal\.eps1_a: in \(0, 1\)"),
        ("conformal.eps1_b=1", r"conformal\.eps1_b: in \(0, 1\)"),
    ],
)
def test_bad_values_are_named(override: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        load_config(None, [override])


def test_bad_toml_types(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text('[agent]\ntau2 = "ten"\n')
    with pytest.raises(ConfigError, match=r"agent\.tau2: expected float"):
        load_config(path)
    path.write_text("[agent\n")
    with pytest.raises(ConfigError, match="invalid TOML"):
        load_config(path)
    with pytest.raises(ConfigError, match=r"missing\.toml: no such config file"):
        load_config(tmp_path / "missing.toml")


def test_a_retired_key_in_a_file_is_named_with_its_replacement(tmp_path: Path) -> None:
    path = tmp_path / "old.toml"
    path.write_text("[conformal]\neps1 = 0.2\n")
    with pytest.raises(ConfigError, match=r"conformal\.eps1: replaced by conformal\.eps1_a"):
        load_config(path)
