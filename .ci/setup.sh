#!/usr/bin/env bash
# Set up .venv for drivefail on a fresh machine with Python 3.11.
#   bash .ci/setup.sh        -> the app and the CLI
#   bash .ci/setup.sh test   -> plus the test tools and Debian's chromium for the browser tests
# torch==2.13.0 goes in first: a bare "torch" requirement with no torch installed makes pip pull a
# multi-GB CUDA build (see DEVELOPERS.md); with it present, pyproject's torch>=2.4 is satisfied.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-$(command -v python3.11 || command -v python3)}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install -q --disable-pip-version-check --upgrade pip
.venv/bin/python -m pip install -q --disable-pip-version-check torch==2.13.0
if [ "${1:-}" = "test" ]; then
  .venv/bin/python -m pip install -q --disable-pip-version-check -e '.[test]'
  if [ ! -x /usr/bin/chromium ]; then
    if [ "$(id -u)" = 0 ]; then
      (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium) >/dev/null
    else
      echo "note: /usr/bin/chromium missing (sudo apt-get install chromium); browser tests will be skipped" >&2
    fi
  fi
else
  .venv/bin/python -m pip install -q --disable-pip-version-check -e .
fi
