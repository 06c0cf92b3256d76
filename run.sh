#!/usr/bin/env bash
# Set up oslecs (system libraries, .venv, Python packages) if needed, then run a job.
#   bash run.sh demo    set up, then render the demo scene to demo.mp4 (extra arguments go to oslecs run)
#   bash run.sh test    set up, then run the whole test suite (extra arguments go to pytest)
#   bash run.sh fuzz    set up, then the long fuzz run (100,000 inputs per loader; see benchmarks/fuzz.py)
#   bash run.sh setup   set up only
set -euo pipefail
cd "$(dirname "$0")"
job="${1:-demo}"
shift || true

# System libraries: EGL/GL for headless rendering (see README), OpenMP for numba, venv support.
system_packages=(libegl1 libegl-mesa0 libgl1 libxrender1 libgomp1)
python3 -c 'import ensurepip, venv' 2>/dev/null || system_packages+=(python3-venv)
missing=()
for p in "${system_packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "run.sh: installing system packages: ${missing[*]}"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
  else
    echo "run.sh: warning: missing system packages (${missing[*]}); install them as root for rendering" >&2
  fi
fi

# Python environment, reinstalled only when pyproject.toml changes.
if [ ! -x .venv/bin/python ]; then
  python3 -m venv .venv
fi
stamp=".venv/.oslecs-installed"
want="$(sha256sum pyproject.toml | cut -d' ' -f1)"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  .venv/bin/python -m pip install -q --upgrade pip
  .venv/bin/python -m pip install -q -e ".[test]"
  echo "$want" > "$stamp"
fi

case "$job" in
  setup) ;;
  demo) exec .venv/bin/oslecs run scenes/demo.toml --out demo.mp4 "$@" ;;
  test) exec .venv/bin/python -m pytest -n "${OSLECS_TEST_WORKERS:-auto}" --dist loadfile "$@" ;;
  fuzz) exec .venv/bin/python -m benchmarks.fuzz "$@" ;;
  *) echo "usage: bash run.sh [demo|test|fuzz|setup] [arguments]" >&2; exit 2 ;;
esac
