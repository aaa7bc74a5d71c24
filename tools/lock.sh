#!/usr/bin/env bash
# Re-resolve requirements.in into requirements.lock (exact pins) in a throw-away Python 3.12 venv.
# Run by hand when a dependency is added or upgraded; review the diff; commit both files.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
py="${QUAD_PYTHON:-$(ls -d "${PYENV_ROOT:-$HOME/.pyenv}"/versions/3.12*/bin/python3.12 2>/dev/null | sort -rV | head -1)}"
py="${py:-python3.12}"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
"$py" -m venv "$tmp/venv"
"$tmp/venv/bin/python" -m pip install -q --upgrade pip==26.3
"$tmp/venv/bin/python" -m pip install -q -r "$root/requirements.in" --report "$tmp/report.json"
{
  echo "# Exact pins of requirements.in and everything it pulls in, for Python 3.12 (cp312)."
  echo "# Regenerate with tools/lock.sh; tools/setup.sh installs exactly this."
  "$tmp/venv/bin/python" - "$tmp/report.json" "$root/requirements.in" <<'PY'
import json, re, sys
rep = json.load(open(sys.argv[1]))
extras = {}
for line in open(sys.argv[2]):
    m = re.match(r"\s*([A-Za-z0-9_.-]+)\[([^\]]+)\]", line)
    if m:
        extras[m.group(1).lower()] = m.group(2)
rows = []
for item in rep["install"]:
    name, ver = item["metadata"]["name"], item["metadata"]["version"]
    ex = extras.get(name.lower())
    rows.append(f"{name}[{ex}]=={ver}" if ex else f"{name}=={ver}")
print("\n".join(sorted(rows, key=str.lower)))
PY
} > "$root/requirements.lock"
echo "wrote $root/requirements.lock"
# The optional extra, resolved against the main pins (only what it adds is written).
grep -v '^#' "$root/requirements.lock" | grep -v '\[' > "$tmp/constraints.txt"
"$tmp/venv/bin/python" -m pip install -q -r "$root/requirements-dask.in" -c "$tmp/constraints.txt" --report "$tmp/dask.json"
{
  echo "# Exact pins of requirements-dask.in and what it adds to requirements.lock, for Python 3.12 (cp312)."
  echo "# Regenerate with tools/lock.sh; tools/setup.sh installs exactly this."
  "$tmp/venv/bin/python" -c "import json, sys; r = json.load(open(sys.argv[1])); print('\n'.join(sorted((i['metadata']['name'] + '==' + i['metadata']['version'] for i in r['install']), key=str.lower)))" "$tmp/dask.json"
} > "$root/requirements-dask.lock"
echo "wrote $root/requirements-dask.lock"
