#!/usr/bin/env bash
# Fresh machine -> working checkout: system GL/EGL libraries (Blender's Workbench renders
# headless through Mesa EGL), a local .venv with pinned packages, then the main job: the
# demo scene built, baked and rendered to out/demo.png. `./setup.sh --no-demo` stops
# after the set-up.
set -euo pipefail
cd "$(dirname "$0")"

SYSTEM_LIBS="libegl1 libegl-mesa0 libgl1-mesa-dri libx11-6 libxi6 libxxf86vm1 libxfixes3 libxrender1 libxkbcommon0 libsm6"
missing=$(for p in $SYSTEM_LIBS; do dpkg -s "$p" >/dev/null 2>&1 || echo "$p"; done)
if [ -n "$missing" ]; then
    if [ "$(id -u)" = 0 ]; then
        apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $missing >/dev/null
    else
        echo "Missing system libraries: $missing (install them with apt-get as root)" >&2
        exit 1
    fi
fi

PYTHON=${PYTHON:-python3.11}
[ -x .venv/bin/python ] || "$PYTHON" -m venv .venv
.venv/bin/python -m pip install -q --disable-pip-version-check -r requirements.txt

if [ "${1:-}" != "--no-demo" ]; then
    .venv/bin/python -m tools.demo
fi
