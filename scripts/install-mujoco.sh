#!/usr/bin/env bash
# Installs MuJoCo 3.17.0 (the version mujoco-rs 7.0 binds) into .mujoco/ at the repository root,
# from the PyPI wheel `mujoco==3.17.0`: the shared library and the C headers, nothing else.
#
#   scripts/install-mujoco.sh            # install (does nothing when 3.17.0 is already there)
#   cargo build --release -p harness --features mujoco
#
# Afterwards .mujoco/lib holds libmujoco.so.3.17.0 (and the libmujoco.so link the linker asks
# for) and .mujoco/include the headers. `.cargo/config.toml` points mujoco-rs' build at
# .mujoco/lib (MUJOCO_DYNAMIC_LINK_DIR) and the build script robots/build.rs (shared by robots, harness, tests)
# write that folder into the binaries' run path, so no environment is needed at build or run
# time. Set MUJOCO_DYNAMIC_LINK_DIR yourself to use a MuJoCo 3.17.0 installed elsewhere.
#
# Needs python3 with pip (for the download only; nothing is installed into Python).
set -euo pipefail
cd "$(dirname "$0")/.."

version=3.17.0
dest=.mujoco
lib="$dest/lib/libmujoco.so.$version"

if [[ -f "$lib" && -f "$dest/include/mujoco/mujoco.h" && -L "$dest/lib/libmujoco.so" ]]; then
  echo "MuJoCo $version already installed in $dest/"
  exit 0
fi

case "$(uname -s)-$(uname -m)" in
  Linux-x86_64 | Linux-aarch64) ;;
  *) echo "install-mujoco.sh: only Linux x86_64/aarch64 wheels are handled (this is $(uname -s) $(uname -m))" >&2; exit 2 ;;
esac

tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
echo "downloading the mujoco==$version wheel from PyPI"
python3 -m pip download --quiet --disable-pip-version-check --no-deps \
  --only-binary=:all: "mujoco==$version" -d "$tmp" \
  || { echo "install-mujoco.sh: pip could not download mujoco==$version" >&2; exit 1; }
wheel="$(ls "$tmp"/mujoco-"$version"-*.whl 2>/dev/null | head -n 1)"
[[ -n "$wheel" ]] || { echo "install-mujoco.sh: no mujoco $version wheel was downloaded" >&2; exit 1; }

# Unpack into a staging folder, then move it into place, so an interrupted install never
# leaves a .mujoco/ that looks complete.
stage="$tmp/stage"
python3 - "$wheel" "$stage" "$version" <<'PY'
import os, sys, zipfile
wheel, stage, version = sys.argv[1:]
so = f"mujoco/libmujoco.so.{version}"
with zipfile.ZipFile(wheel) as z:
    names = z.namelist()
    if so not in names:
        sys.exit(f"install-mujoco.sh: {so} is not in {os.path.basename(wheel)}")
    for n in names:
        if n == so:
            out = os.path.join(stage, "lib", os.path.basename(n))
        elif n.startswith("mujoco/include/mujoco/") and n.endswith(".h") and "/experimental/" not in n:
            out = os.path.join(stage, "include", n[len("mujoco/include/"):])
        else:
            continue
        os.makedirs(os.path.dirname(out), exist_ok=True)
        with open(out, "wb") as f:
            f.write(z.read(n))
PY
ln -s "libmujoco.so.$version" "$stage/lib/libmujoco.so"
rm -rf "$dest"
mv "$stage" "$dest"
echo "MuJoCo $version installed in $dest/ ($(du -sh "$dest" | cut -f1))"
