#!/usr/bin/env bash
# Prepares the project-local environment, idempotently:
#   1. Debian packages the renderer and Open3D need (installed with apt-get when root);
#   2. .venv with the pinned Python dependencies (.ci/constraints.txt), skipped when unchanged;
#   3. the Rust extension rust_tools._core in release mode, rebuilt only when its sources change.
# Sourced by .ci/lgvln and .ci/test; prints what it does on stderr.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
PY="${PYTHON:-python3}"
say() { printf '[setup] %s\n' "$*" >&2; }

# ---- 1. system packages -------------------------------------------------------------------
# postgresql: the server the Postgres checkpoint-store test starts a throwaway cluster of
APT_PACKAGES=(libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri libosmesa6 libusb-1.0-0 libgomp1 postgresql)
missing=()
for p in "${APT_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  if [ "$(id -u)" = 0 ]; then
    say "installing system packages: ${missing[*]}"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq >&2
    apt-get install -y -qq --no-install-recommends "${missing[@]}" >&2
  else
    say "missing system packages: ${missing[*]}"
    say "install them with: sudo apt-get install ${missing[*]}"
    exit 1
  fi
fi

# ---- 2. virtualenv and Python dependencies --------------------------------------------------
deps_hash=$(cat "$ROOT/pyproject.toml" "$ROOT/.ci/constraints.txt" "${BASH_SOURCE[0]}" | sha256sum | cut -d' ' -f1)
if [ ! -x "$VENV/bin/python" ]; then
  say "creating $VENV"
  "$PY" -m venv "$VENV"
fi
if [ "$(cat "$VENV/.deps-hash" 2>/dev/null)" != "$deps_hash" ]; then
  say "installing Python dependencies (first run downloads about 3.5 GB, mostly torch; 4-8 minutes)"
  "$VENV/bin/python" -m pip install -q --upgrade pip >&2
  # dependencies of the project and its dev extra, resolved against the pinned constraints
  "$VENV/bin/python" - "$ROOT/pyproject.toml" > "$VENV/.requirements.txt" <<'PYEOF'
import sys, tomllib
project = tomllib.load(open(sys.argv[1], "rb"))["project"]
print("\n".join(project["dependencies"] + project["optional-dependencies"]["dev"]))
PYEOF
  "$VENV/bin/python" -m pip install -q -c "$ROOT/.ci/constraints.txt" -r "$VENV/.requirements.txt" >&2
  echo "$deps_hash" > "$VENV/.deps-hash"
  rm -f "$VENV/.ext-hash"
fi

# ---- 3. the Rust extension ------------------------------------------------------------------
ext_hash=$(cd "$ROOT" && find Cargo.toml Cargo.lock pyproject.toml rust_tools -type f \
  \( -name '*.rs' -o -name '*.toml' -o -name 'Cargo.lock' \) -print0 | sort -z | xargs -0 cat | sha256sum | cut -d' ' -f1)
if [ "$(cat "$VENV/.ext-hash" 2>/dev/null)" != "$ext_hash" ] \
   || ! ls "$ROOT"/rust_tools/_core*.so >/dev/null 2>&1; then
  say "building rust_tools._core (release)"
  log="$VENV/.build.log"
  if ! (cd "$ROOT" && VIRTUAL_ENV="$VENV" PATH="$VENV/bin:$PATH" "$VENV/bin/maturin" develop --release >"$log" 2>&1); then
    cat "$log" >&2
    say "building the extension failed (log above, also in $log)"
    exit 1
  fi
  echo "$ext_hash" > "$VENV/.ext-hash"
fi
export PATH="$VENV/bin:$PATH"
export VIRTUAL_ENV="$VENV"
export MUJOCO_GL="${MUJOCO_GL:-egl}"
