"""``commcp eval run | report | merge``: each subcommand's help lists its own options, and every
``commcp eval ...`` (or ``commcp bench ...``) line of the documentation still parses."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from commcp_apps.cli import build_parser, main
from commcp_runtime.command import split_overrides
from tests.conftest import ROOT

DOCUMENTS = [ROOT / "README.md", ROOT / "deploy" / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
FENCE = re.compile(r"^\s*```")
INLINE = re.compile(r"`([^`]+)`")
COMMAND = re.compile(r"(?:\S*/)?commcp (?:eval|bench) .*", re.DOTALL)
PLACEHOLDER = re.compile(r"\[[^\]]*\]")  # "[same plan options on every shard]"
ENDS = ("&&", "||", "|", ";")


def _fenced_and_prose(text: str) -> tuple[list[str], str]:
    """The fenced blocks' lines (continuations joined) and the prose between them."""
    code: list[str] = []
    prose: list[str] = []
    inside = False
    pending = ""
    for line in text.splitlines():
        if FENCE.match(line):
            inside = not inside
            continue
        if not inside:
            prose.append(line)
        elif line.rstrip().endswith("\\"):
            pending += line.rstrip()[:-1] + " "
        else:
            code.append(pending + line)
            pending = ""
    return code, "\n".join(prose)


def documented_commands() -> list[tuple[str, str]]:
    """``(where, command)`` for every ``commcp eval|bench ACTION ARGS`` a document shows."""
    found = []
    for path in DOCUMENTS:
        code, prose = _fenced_and_prose(path.read_text())
        spans = [m[1].replace("\n", " ") for m in INLINE.finditer(prose)]
        for text in code + spans:
            hit = COMMAND.search(text)
            if hit and len(hit[0].split()) > 3:  # `commcp eval merge` alone names the command
                found.append((str(path.relative_to(ROOT)), hit[0]))
    return found


def _argv(command: str) -> list[str]:
    words = shlex.split(PLACEHOLDER.sub(" ", command), comments=True)
    cut = next((i for i, w in enumerate(words) if w in ENDS), len(words))
    argv = [w for w in words[1:cut] if w not in ("...", "--help")]
    return ["eval" if argv[0] == "bench" else argv[0], *argv[1:]]


def test_the_documents_show_every_eval_subcommand() -> None:
    actions = {_argv(c)[1] for _, c in documented_commands()}
    assert len(documented_commands()) >= 30 and {"run", "report", "merge"} <= actions


@pytest.mark.parametrize(
    ("where", "command"), [pytest.param(*found, id=f"{found[0]}-{i}") for i, found in enumerate(documented_commands())]
)
def test_every_documented_eval_command_parses(where: str, command: str) -> None:
    argv = _argv(command)
    try:
        args, rest = build_parser().parse_known_args(argv)
    except SystemExit:
        pytest.fail(f"{where}: `{command}` does not parse")
    assert args.command == "eval" and args.action in ("run", "report", "merge"), f"{where}: {command}"
    overrides = split_overrides(rest)  # raises on anything but --key.sub=value overrides
    assert not overrides or args.action == "run", f"{where}: {command}: overrides beside {args.action}"


def parse(*argv: str) -> tuple[dict[str, object], list[str]]:
    args, rest = build_parser().parse_known_args(["eval", *argv])
    return vars(args), split_overrides(rest)


def test_the_invocations_of_the_one_parser_days_parse_as_before() -> None:
    args, rest = parse("run", "R", "--scenes", "20", "--seeds", "1", "--jobs", "3", "--time.message_rate=2")
    assert (args["action"], args["results"], args["scenes"], args["seeds"], args["jobs"]) == ("run", "R", 20, 1, 3)
    assert rest == ["time.message_rate=2"] and args["data"] == "data/mmeqa"
    args, _ = parse("run", "--out", "O", "--quick", "--shard", "1/4", "--sweep", "llm", "--chaos-every", "4")
    assert (args["out"], args["quick"], args["shard"], args["sweep"]) == ("O", True, "1/4", "llm")
    assert args["chaos_every"] == 4
    args, _ = parse("run", "R", "--chaos-seed", "1", "--chaos-targets", "agents", "--chaos-max-per-process", "2")
    assert (args["chaos_seed"], args["chaos_targets"], args["chaos_max_per_process"]) == (1, "agents", 2)
    args, _ = parse("report", "R", "--data", "D")
    assert (args["action"], args["results"]) == ("report", "R")
    args, _ = parse("merge", "T", "S0", "S1")
    assert (args["action"], args["results"], args["shards"]) == ("merge", "T", ["S0", "S1"])
    assert parse("run")[0]["results"] == "results/bench"


def _help(capsys: pytest.CaptureFixture[str], *argv: str) -> str:
    with pytest.raises(SystemExit) as exc:
        main(["eval", *argv, "--help"])
    assert exc.value.code == 0
    return capsys.readouterr().out


RUN_ONLY = ("--chaos-every", "--shard", "--sweep", "--quick", "--jobs", "--methods", "--timeout", "--data")


def test_each_subcommand_lists_only_its_own_options(capsys: pytest.CaptureFixture[str]) -> None:
    top = _help(capsys)
    assert all(a in top for a in ("run", "report", "merge")) and "--chaos-every" not in top
    run, _, keys = _help(capsys, "run").partition("configuration keys")
    assert all(flag in run for flag in RUN_ONLY) and "agent.tau2" in keys
    assert not re.search(r"--(seed|config|run)\b", run) and "[SHARD_DIR ...]" not in run
    for action in ("report", "merge"):
        text = _help(capsys, action)
        assert f"usage: commcp eval {action}" in text and "agent.tau2" not in text
        assert not [flag for flag in RUN_ONLY if flag in text.partition("options:")[2]], text
    assert "SHARD_DIR" in _help(capsys, "merge")


def test_refused_flags_of_run_still_say_why(capsys: pytest.CaptureFixture[str]) -> None:
    for bad in (["--seed", "1"], ["--config", "x.toml"], ["--run", "r"]):
        assert main(["eval", "run", "R", *bad]) == 2
        assert "per episode" in capsys.readouterr().err
    assert main(["eval", "report", "R", "--agent.tau2=1"]) == 2
    assert "no overrides" in capsys.readouterr().err
    assert main(["eval", "merge", "T"]) == 2
    assert "SHARD_DIR" in capsys.readouterr().err


def test_the_data_default_is_documented(capsys: pytest.CaptureFixture[str]) -> None:
    assert "default data/mmeqa" in " ".join(_help(capsys, "run").split())
    assert Path(parse("run")[0]["data"]) == Path("data/mmeqa")  # type: ignore[arg-type]


def _fake_benchmark(root: Path, scenes: int = 2) -> Path:
    split = root / "bench" / "test"
    split.mkdir(parents=True)
    for i in range(scenes):
        (split / f"scene_00{i}.json").write_text("{}")
        (split / f"scene_00{i}.questions.json").write_text("{}")
    return root / "bench"


def test_run_prints_where_it_reads_and_writes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import commcp_apps.evaluation.cli as eval_cli

    monkeypatch.setattr(eval_cli, "run_plan", lambda plan, out, *_: 0 if len(plan) == 2 else 1)
    monkeypatch.chdir(tmp_path)
    data = _fake_benchmark(tmp_path)
    assert main(["eval", "run", "res", "--data", "bench", "--methods", "commcp", "--seeds", "1"]) == 0
    out = capsys.readouterr().out
    assert f"benchmark: {data / 'test'} (2 scenes" in out and f"results: {tmp_path / 'res'} " in out


def test_a_refused_override_writes_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """The per-episode check comes before the default benchmark is generated into ./data/mmeqa."""
    monkeypatch.chdir(tmp_path)
    assert main(["eval", "run", "res", "--agent.method=mmfbe"]) == 2
    assert "per episode" in capsys.readouterr().err and not list(tmp_path.iterdir())
