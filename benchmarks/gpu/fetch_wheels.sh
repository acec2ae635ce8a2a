#!/usr/bin/env bash
# Fetch, on a machine with PyPI, the wheels the GPU check needs beyond the device image's packages (which has torch,
# numpy, scipy, matplotlib, tqdm, rich, tensorboard, absl-py, lxml, pyparsing, protobuf, cloudpickle, psutil), for
# its Python 3.12, into .whl/ at the repository root (git-ignored via .git/info/exclude). dm_control's wheel is
# slimmed to what the suite needs (its locomotion / manipulation assets are ~50 MB), so that the carried tree stays
# under the device tool's 64 MiB.
set -euo pipefail
cd "$(git rev-parse --show-toplevel)"
grep -qx '/.whl/' .git/info/exclude || echo '/.whl/' >> .git/info/exclude
rm -rf .whl && mkdir -p .whl
platforms=(--platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_17_x86_64
           --platform manylinux2014_x86_64 --platform manylinux1_x86_64)
python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp "${platforms[@]}" \
    -d .whl stable-baselines3==2.9.2 gymnasium==1.4.0 Farama-Notifications==0.0.6 dm-control==1.0.52 \
    mujoco==4.0.1 mujoco-core==4.0.1 dm-env==2.0 dm-tree==0.1.10 labmaze==1.0.6 PyOpenGL==4.0.0 glfw==2.11.1 \
    shimmy==2.1.0
# slim dm_control: keep the package minus locomotion, manipulation and their assets
tmp=$(mktemp -d)
python3 -m zipfile -e .whl/dm_control-*.whl "$tmp"
rm -rf "$tmp"/dm_control/locomotion "$tmp"/dm_control/manipulation "$tmp"/dm_control/entities
rm .whl/dm_control-*.whl
(cd "$tmp" && python3 -m zipfile -c "$OLDPWD/.whl/dm_control-1.0.52-py3-none-any.whl" dm_control dm_control-*.dist-info)
rm -rf "$tmp"
du -sh .whl
