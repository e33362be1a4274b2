"""Tiny episode specs for agent tests."""

from __future__ import annotations

from commcp_runtime.schema import CameraSpec, EpisodeSpec, QuestionSpec, RobotSpec, TimeModel


def question(qid: str, owner: str, target: str = "pillow") -> QuestionSpec:
    return QuestionSpec(
        qid=qid,
        owner=owner,
        qtype="identification",
        text=f"What colour is the {target}?",
        choices=("red", "blue", "green", "white"),
        target_categories=(target,),
        evidence_ids=(7,),
        attribute="colour",
        room="",
    )


def episode(run: str = "t") -> EpisodeSpec:
    return EpisodeSpec(
        run=run,
        sender="sim",
        seq=0,
        sim_time=0.0,
        scene_id="tiny",
        area_m2=100.0,
        bounds=(0.0, 0.0, 10.0, 10.0),
        rooms=("bedroom 1",),
        robots=(RobotSpec(rid="r0", start=(1.0, 1.0, 0.0)), RobotSpec(rid="r1", start=(8.0, 8.0, 0.0))),
        questions=(question("q0", "r0"), question("q1", "r1", "tv")),
        time=TimeModel(mode="sim", speed=1.0, message_rate=1.0, t_max=750.0, step_length=3.0),
        camera=CameraSpec(width=64, height=48, hfov_deg=120.0, height_m=1.5, tilt_deg=-30.0, max_depth_m=10.0),
    )
