"""What a long-lived worker keeps of the clients it served: no shared-memory segment of theirs
stays mapped (Zenoh 1.10 never unmaps a sender's segment in the receiver), and its caches fed
from query contents are bounded."""

from __future__ import annotations

import asyncio
import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from commcp_apps.launcher import socket_dir
from commcp_runtime import household
from commcp_runtime.bus import Bus, BusConfig
from commcp_runtime.config import load_config
from commcp_runtime.inference import InferenceClient, chat
from inference_worker.backends.base import ChoiceItem
from inference_worker.backends.oracle import OracleBackend
from inference_worker.server import worker_bus_config
from tests.conftest import Children

CONTEXT = {"kind": "object_relevance", "observed": {"category": "pillow"},
           "request": {"qid": "q0", "target_categories": ["bed"]}}  # fmt: skip


def shm_enabled(config: BusConfig) -> bool:
    enabled: str = config.to_zenoh().get_json("transport/shared_memory/enabled")
    return enabled == "true"


def test_the_workers_session_has_shared_memory_off_and_others_keep_it() -> None:
    section = load_config(None, ["bus.connect=tcp/127.0.0.1:7447", "bus.connect_timeout_s=3"]).bus
    worker = worker_bus_config(section)
    assert not shm_enabled(worker)
    assert (worker.mode, worker.listen, worker.connect) == ("peer", ("tcp/127.0.0.1:0",), ("tcp/127.0.0.1:7447",))
    assert worker.connect_timeout_s == 3
    assert shm_enabled(BusConfig())  # agents and the sim still use it among themselves


def shm_segments(pid: int) -> list[str]:
    """The Zenoh shared-memory files a process holds open."""
    fd_dir = Path(f"/proc/{pid}/fd")
    targets = []
    for fd in os.listdir(fd_dir):
        try:
            targets.append(os.readlink(fd_dir / fd))
        except OSError:  # closed meanwhile
            continue
    return [t for t in targets if t.startswith("/dev/shm/") and t.endswith(".zenoh")]


@pytest.fixture
def short_dir() -> Iterator[Path]:
    """A directory for a unix socket (its path must stay under 108 bytes)."""
    with socket_dir() as path:
        yield path


def test_worker_maps_no_shared_memory_of_a_client_that_sent_it_images(children: Children, short_dir: Path) -> None:
    endpoint = f"unixsock-stream/{short_dir / 'w.sock'}"
    proc = children.start("-m", "inference_worker", "--replica", "f0", "--listen", endpoint, "--log-level", "WARNING")
    image = np.random.default_rng(0).integers(0, 255, (240, 320, 3), dtype=np.uint8)  # a camera frame, 230 KB

    async def scenario() -> None:
        # This client's session has shared memory on (the default), as an agent's has: a
        # worker with it on would map this process' 16 MiB pool at the first image.
        async with await Bus.open(BusConfig(listen=(), connect=(endpoint,))) as bus:
            vlm = InferenceClient(bus, "oracle", run="t", sender="r0", timeout=10)
            await vlm.wait_ready(30)
            await asyncio.sleep(0.2)  # queryable declarations spread after the token
            prompt = chat(None, "Is a pillow relevant to a bed?")
            for seed in range(3):  # plain queries and batches, all carrying the image
                asks = [vlm.choice(prompt, ("A", "B", "C", "D"), CONTEXT, image=image, seed=seed + k)
                        for k in range(1 + seed)]  # fmt: skip
                results = await asyncio.gather(*asks)
                assert all(r.oracle for r in results)
            assert shm_segments(proc.pid) == []

    asyncio.run(scenario())
    assert proc.poll() is None


def test_category_names_from_queries_fill_bounded_caches_only() -> None:
    """The oracle's relevance judgments cache taxonomy look-ups by the category names in the
    queries; names a client makes up must not grow the worker without bound."""
    oracle = OracleBackend()
    household.rooms_of_category.cache_clear()
    household.hosts_of_category.cache_clear()
    household.canonical_category.cache_clear()
    bound = household.CATEGORY_CACHE_SIZE
    items = [ChoiceItem(messages=(("user", "?"),), options=("A", "B", "C", "D"),
                        context={"kind": "object_relevance", "observed": {"category": f"gadget {i}"},
                                 "request": {"qid": "q0", "target_categories": ["bed"]}})
             for i in range(bound + 200)]  # fmt: skip
    assert len(oracle.choice_batch(items)) == bound + 200
    for cached in (household.rooms_of_category, household.hosts_of_category, household.canonical_category):
        info = cached.cache_info()
        assert info.maxsize == bound and info.currsize == bound
    assert household.rooms_of_category("bed") == household.rooms_of_category("beds")  # still right after eviction
