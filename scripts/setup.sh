#!/usr/bin/env bash
# One-time, idempotent set-up used by `make demo` and `make test`:
#   1. the Debian GL libraries MuJoCo needs for headless rendering (only if missing);
#   2. .venv with the pinned environment.txt and dr2_lite installed in editable mode.
# Re-running does nothing once .venv matches environment.txt (a stamp file records its hash).
set -euo pipefail
cd "$(dirname "$0")/.."

gl_packages="libegl1 libgl1-mesa-dri libosmesa6"
missing=""
for pkg in $gl_packages; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing="$missing $pkg"
done
if [ -n "$missing" ]; then
  echo "setup: installing Debian GL libraries for headless MuJoCo:$missing"
  if [ "$(id -u)" -eq 0 ]; then sudo=""; elif command -v sudo >/dev/null; then sudo="sudo"; else
    echo "setup: need root (or sudo) to run: apt-get install -y$missing" >&2; exit 1; fi
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends $missing
fi

stamp=.venv/.dr2_lite-installed
want=$(cat environment.txt pyproject.toml | sha256sum | cut -d' ' -f1)
if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then
  exit 0
fi
[ -x .venv/bin/python ] || python3 -m venv .venv
echo "setup: installing environment.txt into .venv (about 2 minutes the first time)"
pip_install() {  # quiet on success; on failure show pip's output and stop
  if ! .venv/bin/python -m pip install -q --disable-pip-version-check "$@" > .venv/pip.log 2>&1; then
    cat .venv/pip.log >&2
    echo "setup: pip install $* failed" >&2
    exit 1
  fi
}
pip_install -r environment.txt
pip_install --no-deps --no-build-isolation -e .
.venv/bin/python -c "import torch, dr2_lite; assert torch.__version__.startswith('2.13.0'), torch.__version__"
echo "$want" > "$stamp"
