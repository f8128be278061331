# Sourced by the set-up scripts: installs the Debian packages the build needs, once.
# (clang/libclang for bindgen-based -sys crates; pkg-config for native libraries;
# libopencv-dev for the segmentation stage; a Python 3 with venv for the interop test
# that runs the PyPI ur-rtde client, tests/ur_e2e.rs.)
need=()
for p in clang libclang-dev pkg-config libopencv-dev fonts-dejavu-core; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || need+=("$p")
done
if ! python3 -c 'import venv, ensurepip' 2>/dev/null; then
  need+=(python3 python3-venv)
fi
if [ ${#need[@]} -gt 0 ]; then
  if [ "$(id -u)" -ne 0 ]; then
    echo "missing Debian packages: ${need[*]} (run as root, or install them)" >&2
    exit 1
  fi
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -q
  apt-get install -y -q --no-install-recommends "${need[@]}"
fi
command -v cargo >/dev/null || { echo "cargo not found: install the Rust toolchain" >&2; exit 1; }
rustup component list --installed 2>/dev/null | grep -q clippy || rustup component add clippy rustfmt 2>/dev/null || true
