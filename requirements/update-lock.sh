#!/usr/bin/env bash
# Refresh requirements/lock.txt: every extra of pyproject.toml resolved to the newest versions the
# registry serves, for every Python >= 3.11 on every platform (uv's universal resolution; pins fork
# by Python version where a package's newest release needs a newer Python).
# Use: bash requirements/update-lock.sh            (uv from PATH, else installed into .venv)
#      bash requirements/update-lock.sh --upgrade-package numpy   (move one package only)
set -euo pipefail
cd "$(dirname "$0")/.."
uv=$(command -v uv || true)
if [ -z "$uv" ]; then
  [ -x .venv/bin/uv ] || { python3 -m venv .venv && .venv/bin/pip install -q uv; }
  uv=.venv/bin/uv
fi
args=("$@")
[ ${#args[@]} -eq 0 ] && args=(--upgrade)
"$uv" pip compile pyproject.toml --all-extras --universal --python-version 3.11 \
  --custom-compile-command "bash requirements/update-lock.sh" "${args[@]}" -q -o requirements/lock.txt
echo "requirements/lock.txt: $(grep -c "==" requirements/lock.txt) pins"
