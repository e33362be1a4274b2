"""bench/bench_advanced.py in its tiny configuration, its sections at once (about 10 s), so
that the measurements behind docs/architecture.md ("Recovery by hand, not by zenoh.ext")
cannot rot. The bench runs as a child process in a session of its own (its section and
hostile-publisher children with it), stopped at teardown whatever happens; every Zenoh
session it opens ends with it. Only what does not depend on the machine's speed is checked."""

from __future__ import annotations

import re
import subprocess

import pytest

from tests.conftest import ROOT, Children


@pytest.mark.timeout(180)
def test_the_advanced_bench_measures_what_the_architecture_says(children: Children) -> None:
    proc = children.start(str(ROOT / "bench" / "bench_advanced.py"), "--tiny", "--parallel")
    try:
        out, err = proc.communicate(timeout=170)
    except subprocess.TimeoutExpired:
        pytest.fail("the tiny bench did not finish within 170 s")  # the fixture stops it and its children
    text = out.decode(errors="replace")
    assert proc.returncode == 0, f"{text[-3000:]}\n{err.decode(errors='replace')[-3000:]}"
    for section in ("seqs", "history", "acl", "miss", "hostile", "overhead"):
        assert re.search(rf"^\({section}: [\d.]+ s\)$", text, re.M), f"no {section} section:\n{text}"
    # Zenoh numbers each advanced publisher (one per key) from 0; a restart is a new source, from 0 again
    assert re.search(r"^\| 4 \| r0/message/r1 \| (\w+)/\d+ \| 1 \|$", text, re.M), text
    first, restarted = (
        re.search(rf"^\| {seq} \| r0/status \| (\w+)/\d+ \| {sn} \|$", text, re.M) for seq, sn in ((0, 0), (9, 0))
    )
    assert first and restarted and first[1] != restarted[1], text
    assert re.search(r"^\| 16 \| 8 \| gone \| 0 \(-\) \| - \|$", text, re.M), text  # the cache dies with its publisher
    # the project's access control lets session.put through, nothing of the advanced pub/sub
    assert re.search(r"^\| project \| \d/5 \| 0/5 \| 0/5 \| 0/5 \|$", text, re.M), text
    assert re.search(r"^\| project\+adv \| 5/5 \| [1-5]/5 \| [1-5]/5 \| [1-5]/5 \|$", text, re.M), text
    # a gap with an unanswered cache query: the advanced subscriber delivers nothing of the flood
    assert re.search(r"^\| advanced \| 2000 x 4000 B \| 0 \|", text, re.M), text
