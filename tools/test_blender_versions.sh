#!/usr/bin/env bash
# Runs the whole test suite again under the LTS releases the manifest declares (as the bpy
# module), each in its own venv with requirements.txt's pins but that bpy.
# Usage: tools/test_blender_versions.sh [BPY_VERSION ...]   (default: 4.2.23 4.5.17)
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3.11}
pins=$(mktemp)
trap 'rm -f "$pins"' EXIT
grep -v '^bpy==' requirements.txt > "$pins"
for version in "${@:-4.2.23 4.5.17}"; do
    for v in $version; do
        venv=".venv-bpy$v"
        [ -x "$venv/bin/python" ] || "$PYTHON" -m venv "$venv"
        "$venv/bin/python" -m pip install -q --disable-pip-version-check -r "$pins" "bpy==$v"
        echo "== Blender $("$venv/bin/python" -c 'import bpy; print(bpy.app.version_string)')"
        "$venv/bin/python" -m pytest -q
    done
done
