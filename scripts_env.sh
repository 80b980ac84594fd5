# Shared by run.sh and test.sh: make .venv with wifi-survey installed, once.
# Idempotent and quiet: the first run of either script installs the app *and* the test tools (so
# any later run.sh/test.sh, in any order, installs nothing) and says one line; pip's own output
# goes to .venv/install.log, shown only when the install fails. Re-installs when pyproject.toml
# or the Python changes (its hash is the stamp, not its mtime: a checkout does not trigger it).
# torch: the CPU build lying on this disk (a loose `torch>=2.1` in pyproject lets the Jetson's own
# build satisfy it); installed first so pip never pulls a CUDA build.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
venv="${WIFI_SURVEY_VENV:-$here/.venv}"
stamp="$venv/.installed"
log="$venv/install.log"
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
fi
want="$({ cat "$here/pyproject.toml"; "$venv/bin/python" -VV; } | sha256sum | cut -d' ' -f1)"
if [ "$(cat "$stamp" 2>/dev/null || true)" != "$want" ]; then
  echo "setting up $venv (first run: a few minutes; log: $log)" >&2
  if ! {
    "$venv/bin/python" -m pip install --upgrade pip &&
    { "$venv/bin/python" -c "import torch" 2>/dev/null || [ "$(uname -m)" != "x86_64" ] ||
      "$venv/bin/python" -m pip install "torch==2.13.0"; } &&
    "$venv/bin/python" -m pip install -e "$here[test]"
  } >"$log" 2>&1; then
    tail -n 20 "$log" >&2
    echo "set-up failed; the whole pip log is in $log" >&2
    exit 1
  fi
  echo "$want" >"$stamp"
fi
