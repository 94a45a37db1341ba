"""`reachnav verify`: check every artifact's manifest (readable, complete) and every finished
artifact's units against the digests in it, this config's and the others in the workspace."""

from __future__ import annotations

from pipelines.stages import common
from pipelines.stages.units import damaged as damaged_in
from pipelines.store import STAGES, Artifact, Store, StoreError


def run(session, force: bool = False):
    """Yield one line per artifact; fail naming each damaged manifest and counting damaged units."""
    bad_manifests, damaged, checked = [], 0, 0
    for label, art in _artifacts(session):
        if art.damage:
            bad_manifests.append(str(art.manifest_path))
            yield f"{label:40s} {art.key}  DAMAGED: {art.damage} (rerun `reachnav {art.stage}`)"
            continue
        if not art.done:
            yield f"{label:40s} {art.key}  not finished"
            continue
        checked += 1
        bad = damaged_in(art, art.manifest())
        damaged += len(bad)
        state = "ok" if not bad else f"DAMAGED: {', '.join(bad)} (rerun `reachnav {art.stage}`)"
        yield f"{label:40s} {art.key}  {state}"
    if bad_manifests or damaged:
        raise StoreError(_failure(bad_manifests, damaged))
    if not checked:
        raise StoreError(f"{session.workspace}: no finished artifact of this config to verify")


def _artifacts(session) -> list[tuple[str, Artifact]]:
    """(label, artifact): this config's plan, then every other artifact folder in the workspace."""
    rows = common.plan_for(session).rows()
    out = [(f"{stage} {variant}".strip(), art) for stage, variant, art in rows]
    planned = {(art.stage, art.key) for _, art in out}
    versions = {art.stage: art.version for _, art in out}
    store = Store(session.workspace)
    for stage in STAGES:
        for key in store.existing(stage):
            if (stage, key) not in planned:
                art = Artifact(store.root, stage, key, versions.get(stage, 0))
                out.append((f"{stage} (another config)", art))
    return out


def _failure(bad_manifests: list[str], damaged: int) -> str:
    """The error line: each damaged manifest by path, and how many units are damaged."""
    parts = []
    if bad_manifests:
        parts.append(f"{len(bad_manifests)} damaged manifests ({', '.join(bad_manifests)})")
    if damaged:
        parts.append(f"{damaged} damaged units")
    return " and ".join(parts) + "; rerun their stages to redo them"
