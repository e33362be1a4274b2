"""Taking over from a crashed predecessor: what a restarted agent rebuilds from the sim
host's ``rejoin`` reply (own publications, the publications still to charge, the action
to re-send for the latest observation) and, in real-time mode, from its partners."""

from __future__ import annotations

import contextlib
import logging

from agents.inbox import Inbox, Recover, decode_any
from commcp_runtime.errors import CommCPError
from commcp_runtime.schema import (
    Action,
    CalibratedMessage,
    Envelope,
    EpisodeSpec,
    Observation,
    Rejoin,
    SharedAnswer,
)
from commcp_runtime.schema.publications import Published, history_entry

log = logging.getLogger("agent")


def restore_publications(rejoin: Rejoin, rid: str, sent: dict[int, Published]) -> list[tuple[int, Envelope]]:
    """``rid``'s own publications in the sim's record, by seq in record order, put back into
    ``sent`` (what its ``history`` serves)."""
    own: list[tuple[int, Envelope]] = []
    for payload in rejoin.own_publications():
        msg = decode_any(payload)
        if isinstance(msg, Envelope) and msg.sender == rid:
            sent[msg.seq] = history_entry(payload, msg)
            own.append((msg.seq, msg))
    return own


def orphans(rejoin: Rejoin, own: list[tuple[int, Envelope]]) -> list[int]:
    """Charged publications the predecessor sent after its last action: charged with the next one."""
    return [s for s, m in own if s > rejoin.comm_seq and isinstance(m, CalibratedMessage | SharedAnswer)]


def resume_action(run: str, rid: str, rejoin: Rejoin) -> Action:
    """The predecessor's last action again (steps are idempotent per seq): its observation."""
    return Action(
        run=run,
        sender=rid,
        seq=rejoin.next_seq - 1,
        sim_time=rejoin.sim_time,
        kind="observe",
        goal=(0.0, 0.0),
        goal_yaw=0.0,
        answers=(),
        message_seqs=(),
        comm_seq=-1,
    )


async def recover_everything(rid: str, spec: EpisodeSpec, recover: Recover, inbox: Inbox) -> None:
    """Every partner's publications so far into the inbox (real-time mode has no marks to recover by)."""
    for r in spec.robots:
        if r.rid != rid:
            with contextlib.suppress(CommCPError):
                payloads, not_for_me = await recover(r.rid, 0, 2**31)
                inbox.on_skipped(r.rid, not_for_me)
                for payload in payloads:
                    inbox.on_payload(payload, r.rid)


def log_rejoined(rid: str, run: str, rejoin: Rejoin, latest: Observation, own: int) -> None:
    log.warning(
        "%s rejoined run %s at %.1f s: action %d, %d committed answers, %d own publications, "
        "%d past views re-rendered into its maps",
        rid,
        run,
        latest.sim_time,
        rejoin.next_seq,
        len(rejoin.answers),
        own,
        len(rejoin.views) - 1,
    )
