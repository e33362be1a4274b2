"""Scene files: plain, sorted-key JSON; ``load(save(scene)) == scene``, byte-stable."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from commcp_runtime.files import write_atomic
from sim_host.world.model import Door, Room, Scene, SceneObject, Wall

FORMAT = "commcp-scene/1"


def scene_to_dict(scene: Scene) -> dict[str, Any]:
    return {
        "format": FORMAT,
        "scene_id": scene.scene_id,
        "seed": scene.seed,
        "area_m2": scene.area_m2,  # informative; recomputed from the rooms on load
        "bounds": list(scene.bounds),
        "wall_height": scene.wall_height,
        "rooms": [{"name": r.name, "type": r.room_type, "rect": list(r.rect)} for r in scene.rooms],
        "walls": [{"start": list(w.start), "end": list(w.end), "gaps": [list(g) for g in w.gaps]} for w in scene.walls],
        "doors": [
            {"center": list(d.center), "width": d.width, "along_x": d.along_x, "rooms": list(d.rooms), "state": d.state}
            for d in scene.doors
        ],
        "objects": [_object_to_dict(o) for o in scene.objects],
    }


def _object_to_dict(obj: SceneObject) -> dict[str, Any]:
    return {
        "id": obj.instance_id,
        "category": obj.category,
        "colour": obj.colour,
        "rgb": list(obj.rgb),
        "position": list(obj.position),
        "size": list(obj.size),
        "yaw": obj.yaw,
        "room": obj.room,
        "state": obj.state,
        "host": obj.host,
    }


def _pair(values: list[float]) -> tuple[float, float]:
    a, b = values
    return (float(a), float(b))


def _triple(values: list[float]) -> tuple[float, float, float]:
    a, b, c = values
    return (float(a), float(b), float(c))


def scene_from_dict(data: dict[str, Any]) -> Scene:
    if data.get("format") != FORMAT:
        raise ValueError(f"not a {FORMAT} scene (format={data.get('format')!r})")
    x0, y0, x1, y1 = (float(v) for v in data["bounds"])
    rooms = tuple(Room(r["name"], r["type"], _rect(r["rect"])) for r in data["rooms"])
    walls = tuple(Wall(_pair(w["start"]), _pair(w["end"]), tuple(_pair(g) for g in w["gaps"])) for w in data["walls"])
    doors = tuple(
        Door(_pair(d["center"]), float(d["width"]), bool(d["along_x"]), (d["rooms"][0], d["rooms"][1]), d["state"])
        for d in data["doors"]
    )
    objects = tuple(
        SceneObject(
            int(o["id"]),
            o["category"],
            o["colour"],
            (int(o["rgb"][0]), int(o["rgb"][1]), int(o["rgb"][2])),
            _triple(o["position"]),
            _triple(o["size"]),
            float(o["yaw"]),
            o["room"],
            o["state"],
            int(o["host"]),
        )
        for o in data["objects"]
    )
    return Scene(
        str(data["scene_id"]),
        int(data["seed"]),
        (x0, y0, x1, y1),
        rooms,
        walls,
        doors,
        objects,
        float(data["wall_height"]),
    )


def _rect(values: list[float]) -> tuple[float, float, float, float]:
    x0, y0, x1, y1 = (float(v) for v in values)
    return (x0, y0, x1, y1)


def dumps_scene(scene: Scene) -> str:
    """The scene as JSON text (indented, sorted keys, trailing newline)."""
    return json.dumps(scene_to_dict(scene), sort_keys=True, indent=1) + "\n"


def loads_scene(text: str) -> Scene:
    return scene_from_dict(json.loads(text))


def save_scene(scene: Scene, path: str | Path) -> Path:
    out = Path(path)
    write_atomic(out, dumps_scene(scene))
    return out


def load_scene(path: str | Path) -> Scene:
    return loads_scene(Path(path).read_text(encoding="utf-8"))
