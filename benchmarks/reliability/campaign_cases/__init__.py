"""Campaign cases, one module per area; each exposes `cases(ws: Workspace) -> list[Case]`."""
