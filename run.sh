#!/usr/bin/env bash
# Set up (first run only, quietly: scripts_env.sh) and start wifi-survey: the TUI on the simulated
# robot unless the config names a real one. Extra arguments go to wifi-survey (e.g. ./run.sh simulate --help).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
source "$here/scripts_env.sh"
exec "$venv/bin/wifi-survey" "$@"
