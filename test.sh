#!/usr/bin/env bash
# Set up (first run only) and run the default test suite. Extra arguments go to pytest.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
source "$here/scripts_env.sh"
# tmux: the real-terminal TUI tests drive wifi-survey through it; strace: the power-cut (fsync)
# audit of the recorder. Installed when missing and possible (tried once per venv: a machine
# where it fails says so once, not on every run); otherwise those tests skip, saying why.
missing=""
for tool in tmux strace; do command -v "$tool" >/dev/null 2>&1 || missing="$missing $tool"; done
if [ -n "$missing" ] && [ ! -f "$venv/.apt-tried" ] && command -v apt-get >/dev/null 2>&1 \
    && [ "$(id -u)" = 0 ]; then
  touch "$venv/.apt-tried"
  (apt-get update -qq && apt-get install -y -qq $missing) >/dev/null 2>&1 \
    || echo "note: could not install$missing; the tests that need them will be skipped"
fi
cd "$here"
"$venv/bin/ruff" check --quiet .
exec "$venv/bin/python" -m pytest -q "$@"
