#!/usr/bin/env bash
# The install matrix: the wheel built from this checkout, installed as users install it, one extra at a time,
# each in a fresh venv outside the checkout, each running its smoke check (scripts/install_smoke.py):
#   core     check_env on every registered id (no matplotlib)
#   rl       a short PPO, saved, loaded by agents.load_sb3
#   offline  a tiny Minari dataset written and read back, BC and FQE a few steps
#   ray      a two-trial sweep on Ray
#   docs     mkdocs build --strict
#   plot     the demo's picture
# and then: the behaviour dataset ("mixture" clinic) and the reference episodes written by the wheel equal the
# checkout's (.venv, the editable install of the README's test command), episode for episode.
#
#   bash scripts/install_matrix.sh [extra ...]     (default: all; .ci/run calls it after the test command)
set -euo pipefail
repo="$(cd "$(dirname "$0")/.." && pwd)"
work="$(mktemp -d "${TMPDIR:-/tmp}/tissue_env_matrix.XXXXXX")"
trap 'rm -rf "$work"' EXIT
extras=("$@")
[ ${#extras[@]} -gt 0 ] || extras=(core rl offline ray docs plot)
smoke="$work/install_smoke.py"
cp "$repo/scripts/install_smoke.py" "$smoke"   # run from outside the checkout: only the wheel can be imported

echo "== building the wheel"
# from a copy of the tracked and untracked-but-not-ignored files: a stale build/ of the checkout (setuptools
# reuses build/lib) could put files in the wheel that the checkout no longer has
mkdir -p "$work/src"
(cd "$repo" && git ls-files -co --exclude-standard -z | xargs -0 cp --parents -t "$work/src")
"$repo/.venv/bin/python" -m pip wheel -q --no-deps -w "$work/wheel" "$work/src"
wheel="$(ls "$work"/wheel/tissue_env-*.whl)"
echo "   $(basename "$wheel")"

venv_for() {   # venv_for NAME EXTRA: a fresh venv $v with the wheel (and its extra) installed
    local extra="$2"
    v="$work/venv-$1"
    python3 -m venv "$v"
    if [ "$extra" = rl ] || [ "$extra" = offline ] || [ "$extra" = ray ]; then
        "$v/bin/pip" install -q torch==2.13.0   # the CPU build first (a plain torch pulls CUDA)
    fi
    if [ -n "$extra" ]; then
        "$v/bin/pip" install -q "$wheel[$extra]"
    else
        "$v/bin/pip" install -q "$wheel"
    fi
}

cd "$work"   # never the checkout: its tissue_env/ would shadow the installed one
for x in "${extras[@]}"; do
    echo "== $x"
    t0=$(date +%s)
    case "$x" in
        core) venv_for core "" ; "$v/bin/python" "$smoke" core ;;
        rl) venv_for rl rl ; "$v/bin/python" "$smoke" rl ;;
        offline)
            venv_for offline offline
            "$v/bin/python" "$smoke" offline --out "$work/offline_wheel.json"
            "$v/bin/python" "$smoke" episode --out "$work/episode_wheel.json"
            "$repo/.venv/bin/python" "$smoke" offline --checkout --out "$work/offline_checkout.json"
            "$repo/.venv/bin/python" "$smoke" episode --checkout --out "$work/episode_checkout.json"
            cmp "$work/offline_wheel.json" "$work/offline_checkout.json" \
                || { echo "the wheel's behaviour dataset differs from the checkout's"; exit 1; }
            cmp "$work/episode_wheel.json" "$work/episode_checkout.json" \
                || { echo "the wheel's reference episodes differ from the checkout's"; exit 1; }
            echo "offline: the wheel's dataset and reference episodes equal the checkout's" ;;
        ray) venv_for ray ray ; "$v/bin/python" "$smoke" ray ;;
        docs) venv_for docs docs ; "$v/bin/python" "$smoke" docs --docs-root "$repo" ;;
        plot) venv_for plot plot ; "$v/bin/python" "$smoke" plot ;;
        *) echo "unknown extra '$x'; allowed: core rl offline ray docs plot"; exit 2 ;;
    esac
    echo "   $x: $(( $(date +%s) - t0 )) s"
    rm -rf "$work/venv-$x"
done
echo "== install matrix passed: ${extras[*]}"
