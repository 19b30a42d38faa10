#!/usr/bin/env bash
# Build TSID (the step benchmark's peer) from source into a venv that has qpwipe installed.
#
# Usage: benchmarks/install_tsid.sh [VENV] [BUILD_DIR]     (defaults: .venv, build/tsid)
#        make tsid                                          (the same, into the project's .venv)
#
# Why from source: the binary `tsid` wheel's RobotWrapper raises MemoryError with the Pinocchio
# (pin 4.1) that qpwipe installs, so libtsid and tsid are built from their PyPI (cmeel) sdists
# against the pin, eigenpy and coal already in VENV, which this script pins so that no build
# requirement can move them. Without build isolation, because an isolated build finds
# Pinocchio but not Eigen (qpwipe does not install cmeel-eigen); eiquadprog is both a build and
# a runtime dependency. About 16 minutes on 2 cores (libtsid 6, tsid 10); 2 compile jobs.
set -euo pipefail

TSID_VERSION=1.10.0
venv=$(realpath -m "${1:-.venv}")
build=$(realpath -m "${2:-build/tsid}")
pip="$venv/bin/pip"
python="$venv/bin/python"

if [ ! -x "$python" ]; then
    echo "install_tsid: no Python at $python (create the venv first: make test or make demo)" >&2
    exit 2
fi
if ! "$python" -c "import pinocchio" 2>/dev/null; then
    echo "install_tsid: $venv has no Pinocchio; install qpwipe into it first" >&2
    exit 2
fi
if "$python" -c "import tsid" 2>/dev/null; then
    echo "install_tsid: tsid is importable in $venv already"
    exit 0
fi

mkdir -p "$build/wheels"
pins="$build/pins.txt"
"$pip" freeze | grep -iE '^(pin|libpinocchio|eigenpy|coal|libcoal|numpy|scipy|cmeel[a-z-]*|jrl-cmakemodules)==' > "$pins"
version() { grep -i "^$1==" "$pins" | cut -d= -f3; }

"$pip" install --quiet -c "$pins" "cmeel[build]" \
    "pin[build]==$(version pin)" "libpinocchio[build]==$(version libpinocchio)" \
    "eigenpy[build]==$(version eigenpy)" "coal[build]==$(version coal)" \
    "libcoal[build]==$(version libcoal)" "eiquadprog[build]"

export CMEEL_JOBS="${CMEEL_JOBS:-2}" CMEEL_RUN_TESTS=OFF
for package in libtsid tsid; do
    if ! ls "$build/wheels/$package-$TSID_VERSION-"*.whl >/dev/null 2>&1; then
        echo "install_tsid: building $package $TSID_VERSION (log: $build/$package.log)"
        CMEEL_TEMP_DIR="$build/cmeel-$package" "$pip" wheel -v --no-deps --no-build-isolation \
            --no-binary "$package" -w "$build/wheels" "$package==$TSID_VERSION" \
            > "$build/$package.log" 2>&1 || { tail -20 "$build/$package.log" >&2; exit 1; }
    fi
    "$pip" install --quiet -c "$pins" --no-deps "$build/wheels/$package-$TSID_VERSION-"*.whl
done

"$python" -c "import pinocchio, tsid; print('install_tsid: tsid', tsid.__file__, 'on pin', pinocchio.__version__)"
