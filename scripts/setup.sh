#!/usr/bin/env bash
# One-time, idempotent set-up used by `make demo` and `make test`:
#   1. the Debian GL libraries MuJoCo needs for headless rendering (only if missing);
#   2. .venv with the pinned environment.txt and dr2_lite installed in editable mode, with torch's CUDA
#      build instead of the CPU wheel where an NVIDIA GPU is present (it says which it installed).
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

# 2. torch: the pinned CPU wheel, unless an NVIDIA GPU is present (then the CUDA build of the same version;
#    DR2_TORCH=cpu keeps the CPU wheel there too)
gpu=""
if [ "${DR2_TORCH:-auto}" != cpu ] && command -v nvidia-smi >/dev/null 2>&1; then
  gpu=$(nvidia-smi -L 2>/dev/null | head -n 1 || true)
fi

stamp=.venv/.dr2_lite-installed
want=$( (cat environment.txt pyproject.toml; echo "gpu=${gpu:+yes}") | sha256sum | cut -d' ' -f1)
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
if [ -n "$gpu" ]; then
  echo "setup: NVIDIA GPU found ($gpu): installing the CUDA build of torch 2.13.0 from PyPI (a few GB)"
  # PyPI's Linux torch wheel is the CUDA build; a local +cpu wheel (find-links) would win the tie, so none is read
  if PIP_FIND_LINKS="" .venv/bin/python -m pip install -q --disable-pip-version-check --force-reinstall --no-deps \
       --index-url https://pypi.org/simple "torch==2.13.0" > .venv/pip.log 2>&1 \
     && .venv/bin/python -m pip install -q --disable-pip-version-check "torch==2.13.0" >> .venv/pip.log 2>&1 \
     && .venv/bin/python -c "import torch; assert torch.cuda.is_available()" >> .venv/pip.log 2>&1; then
    .venv/bin/python -c "import torch; print(f'setup: torch {torch.__version__} (CUDA {torch.version.cuda}) sees', torch.cuda.get_device_name(0))"
  else
    echo "setup: the CUDA build of torch could not be installed or sees no GPU (.venv/pip.log); reinstalling the CPU" \
         "wheel: --device auto runs on the CPU and --device cuda is refused" >&2
    pip_install --force-reinstall --no-deps -r <(grep '^torch==' environment.txt)
  fi
else
  echo "setup: no NVIDIA GPU here: torch is the CPU build (--device auto runs on the CPU)"
fi
.venv/bin/python -c "import torch, dr2_lite; assert torch.__version__.startswith('2.13.0'), torch.__version__"
echo "$want" > "$stamp"
