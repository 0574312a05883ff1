#!/usr/bin/env bash
# Wheel check: build the wheel, install it (not editable) into a fresh venv, and run the CLI
# from a temporary directory, so the claims, the profiles and the demo must come from the
# wheel's package data and not from the source tree.
#
# The venv uses --system-site-packages to reuse the heavy dependencies already installed; the
# calibra package itself is force-installed from the wheel into the venv, and the script checks
# that the imported calibra_engine lives in the venv and not in the source tree.
set -euo pipefail
repo="$(cd "$(dirname "$0")/.." && pwd)"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT

# build from a clean copy of the project's files: no stale build/ or egg-info from the checkout
mkdir "$work/src"
if git -C "$repo" rev-parse --is-inside-work-tree >/dev/null 2>&1; then
    git -C "$repo" ls-files -z --cached --others --exclude-standard \
        | (cd "$repo" && xargs -0 tar cf - --) | tar xf - -C "$work/src"
else  # not a git checkout: copy everything but build outputs
    tar cf - -C "$repo" --exclude=./build --exclude=./dist --exclude='*.egg-info' . \
        | tar xf - -C "$work/src"
fi
python -m pip wheel "$work/src" --no-deps --no-build-isolation --quiet -w "$work/dist"
python -m venv --system-site-packages "$work/venv"
venv_python="$work/venv/bin/python"
"$venv_python" -m pip install --quiet --no-deps --no-index --force-reinstall "$work"/dist/calibra-*.whl

cd "$work"
unset PYTHONPATH CALIBRA_CLAIMS_DIR
export CALIBRA_HOME="$work/home"

# calibra_engine, its claims and its demo must all resolve inside the venv
"$venv_python" - "$work/venv" "$repo" <<'EOF'
import sys
from pathlib import Path

venv, repo = Path(sys.argv[1]).resolve(), Path(sys.argv[2]).resolve()
import calibra_engine
from calibra_engine.claims import claims_dir
from calibra_engine.package_data import demo_dir

for what, path in [
    ("calibra_engine", Path(calibra_engine.__file__)),
    ("claims", claims_dir()),
    ("demo", demo_dir()),
]:
    path = path.resolve()
    if not path.exists() or venv not in path.parents or repo in path.parents:
        sys.exit(f"wheel check: {what} resolves to {path}, not to a file inside the venv {venv}")
    print(f"wheel check: {what} -> {path}")
EOF

demo="$("$venv_python" -c 'from calibra_engine.package_data import demo_dir; print(demo_dir())')"
"$work/venv/bin/calibra" audit "$demo" > audit.txt
grep -q "episodes" audit.txt || { echo "wheel check: audit printed no report"; exit 1; }
"$work/venv/bin/calibra" claims > claims.txt
grep -q "smoothness.jerk_spike_rate" claims.txt || { echo "wheel check: claims list is empty"; exit 1; }
"$work/venv/bin/calibra" inspect --save demo.rrd > inspect.txt
test -s demo.rrd || { echo "wheel check: inspect --save wrote no recording"; exit 1; }
# profiles are not written into the installed package
if "$work/venv/bin/calibra" profile "$demo" --name wheel_check 2> profile.txt; then
    echo "wheel check: profile wrote into the installed package"; exit 1
fi
grep -q "package data" profile.txt || { cat profile.txt; exit 1; }
echo "wheel check: ok (audit, claims, inspect --save, profile refusal from the installed wheel)"
