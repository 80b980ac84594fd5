"""Baseline cases: the valid inputs work, missing inputs are refused."""

from __future__ import annotations

from benchmarks.reliability.campaign import Case, Workspace


def cases(ws: Workspace) -> list[Case]:
    out = ws.path("basics")
    return [
        Case("export_valid", ["export", str(ws.bag), "-o", str(out / "a.csv")], expect="ok",
             outputs=[out]),
        Case("train_valid_knn", ["train", str(ws.csv), "-o", str(out / "m"), "--model", "knn"],
             expect="ok", outputs=[out / "m"]),
        Case("export_missing_bag", ["export", str(out / "nope"), "-o", str(out / "b.csv")]),
        Case("train_missing_csv", ["train", str(out / "nope.csv"), "-o", str(out / "m2")]),
    ]
