"""`reachnav verify`: check every finished artifact's units against the digests in its manifest."""

from __future__ import annotations

from pipelines.stages import common
from pipelines.stages.units import damaged as damaged_in
from pipelines.store import StoreError


def run(session, force: bool = False):
    """Yield one line per artifact; fail when any unit is damaged."""
    damaged = checked = 0
    for stage, variant, art in common.plan_for(session).rows():
        label = f"{stage} {variant}".strip()
        if not art.done:
            yield f"{label:40s} {art.key}  " + (art.damage or "not finished")
            continue
        checked += 1
        bad = damaged_in(art, art.manifest())
        damaged += len(bad)
        state = "ok" if not bad else f"DAMAGED: {', '.join(bad)} (rerun `reachnav {stage}`)"
        yield f"{label:40s} {art.key}  {state}"
    if damaged:
        raise StoreError(f"{damaged} damaged units; rerun their stages to redo them")
    if not checked:
        raise StoreError(f"{session.workspace}: no finished artifact of this config to verify")
