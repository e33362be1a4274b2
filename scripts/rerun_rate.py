"""Bytes a recording holds per robot: by entity, per step and per second of logging.

    python scripts/rerun_rate.py run.rrd

Reads a saved recording (``commcp up --rerun save run.rrd``) chunk by chunk and adds up
each chunk's Arrow size (the data before the file's or the wire's LZ4 compression, what
the viewer ingests) under ``robots/<rid>/``; the rate divides by the span of the robot's
``log_time`` (the wall clock of its logging thread) and by its ``sim`` span.
"""

from __future__ import annotations

import sys
from collections import defaultdict
from pathlib import Path


def main() -> None:
    from rerun.chunk import RrdReader

    size: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
    wall: dict[str, list[int]] = defaultdict(list)
    sim: dict[str, list[int]] = defaultdict(list)
    for chunk in RrdReader(Path(sys.argv[1])).stream().to_chunks():
        parts = chunk.entity_path.strip("/").split("/")
        if parts[0] != "robots" or len(parts) < 3:
            continue
        rid, leaf = parts[1], "/".join(parts[2:])
        batch = chunk.to_record_batch()
        size[rid][leaf] += batch.nbytes
        for name, spans in (("log_time", wall), ("sim", sim)):
            if name in batch.schema.names:
                column = batch.column(name).cast("int64").to_pylist()
                spans[rid] += [v for v in column if v is not None]
    for rid in sorted(size):
        total = sum(size[rid].values())
        wall_s = (max(wall[rid]) - min(wall[rid])) / 1e9 or 1.0
        sim_s = (max(sim[rid]) - min(sim[rid])) / 1e9 or 1.0
        print(f"{rid}: {total / 1e6:.2f} MB, {total / wall_s / 1e3:.0f} kB per wall s over {wall_s:.1f} s, "
              f"{total / sim_s / 1e3:.1f} kB per sim s over {sim_s:.0f} s")  # fmt: skip
        for leaf, n in sorted(size[rid].items(), key=lambda kv: -kv[1])[:6]:
            print(f"    {leaf:18s} {n / 1e6:7.2f} MB")


if __name__ == "__main__":
    main()
