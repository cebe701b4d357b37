#!/usr/bin/env python3
"""Generate the Python package and the Java types jar from ``lcm_types/*.lcm`` with lcm-gen.

The ``.lcm`` files are the single source of the message contract. This script writes:

* ``lcm_types/hvlm/`` - the Python classes (``lcm-gen --python``), imported as ``lcm_types.hvlm``;
* ``build/lcm/hvlm_types.jar`` - the Java classes for lcm-spy (``lcm-gen --java`` + ``javac`` + ``jar``).

Both are build outputs (git-ignored) and are regenerated only when a ``.lcm`` file, this script or
the lcm version changes (a content hash is kept in ``build/lcm/stamp``). Run with ``--force`` to
regenerate anyway. Exits non-zero with the tool's output when a step fails.
"""

from __future__ import annotations

import argparse
import hashlib
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SRC_DIR = ROOT / "lcm_types"
PY_OUT = SRC_DIR / "hvlm"
BUILD = ROOT / "build" / "lcm"
JAR = BUILD / "hvlm_types.jar"
STAMP = BUILD / "stamp"
LCM_PACKAGE = "hvlm"


def _tool(name: str) -> str:
    """Find a tool next to the running interpreter (the venv's bin/) first, then on PATH."""
    local = Path(sys.executable).parent / name
    if local.exists():
        return str(local)
    found = shutil.which(name)
    if not found:
        sys.exit(f"gen_lcm: '{name}' not found (run `make setup`)")
    return found


def lcm_jar() -> Path:
    """Path of lcm.jar shipped inside the lcm wheel."""
    import lcm

    jar = Path(lcm.__file__).resolve().parent.parent / "share" / "java" / "lcm.jar"
    if not jar.exists():
        sys.exit(f"gen_lcm: lcm.jar not found at {jar}")
    return jar


def _run(cmd: list[str]) -> None:
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        sys.exit(f"gen_lcm: {' '.join(cmd)} failed ({proc.returncode}):\n{proc.stdout}{proc.stderr}")


def sources() -> list[Path]:
    files = sorted(SRC_DIR.glob("*.lcm"))
    if not files:
        sys.exit(f"gen_lcm: no .lcm files in {SRC_DIR}")
    return files


def content_hash(files: list[Path]) -> str:
    import lcm

    h = hashlib.sha256()
    h.update(Path(__file__).read_bytes())
    h.update((ROOT / "scripts" / "java" / "SpyCheck.java").read_bytes())
    h.update(getattr(lcm, "__version__", "?").encode())
    for f in files:
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def generate_python(files: list[Path]) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        _run([_tool("lcm-gen"), "--python", "--package-prefix", "lcm_types", "--ppath", tmp, *map(str, files)])
        generated = Path(tmp) / "lcm_types" / LCM_PACKAGE
        if PY_OUT.exists():
            shutil.rmtree(PY_OUT)
        shutil.copytree(generated, PY_OUT)


def generate_java(files: list[Path]) -> None:
    javac, jar = shutil.which("javac"), shutil.which("jar")
    if not javac or not jar:
        sys.exit("gen_lcm: javac/jar not found; `make setup` installs a JDK (Debian default-jdk-headless) when run as root")
    src = BUILD / "java-src"
    classes = BUILD / "java-classes"
    for d in (src, classes):
        if d.exists():
            shutil.rmtree(d)
        d.mkdir(parents=True)
    _run([_tool("lcm-gen"), "--java", "--jpath", str(src), *map(str, files)])
    java_files = sorted(str(p) for p in src.rglob("*.java"))
    _run([javac, "-nowarn", "--release", "11", "-cp", str(lcm_jar()), "-d", str(classes), *java_files])
    tmp_jar = JAR.with_suffix(".tmp")
    _run([jar, "cf", str(tmp_jar), "-C", str(classes), "."])
    tmp_jar.replace(JAR)
    # The lcm-spy checker (scripts/java/SpyCheck.java), compiled next to the jar.
    checker = ROOT / "scripts" / "java" / "SpyCheck.java"
    tools = BUILD / "java-tools"
    tools.mkdir(parents=True, exist_ok=True)
    _run([javac, "-nowarn", "-cp", f"{lcm_jar()}:{JAR}", "-d", str(tools), str(checker)])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--force", action="store_true", help="regenerate even if nothing changed")
    parser.add_argument("--no-java", action="store_true", help="skip the Java jar (no JDK)")
    args = parser.parse_args()

    files = sources()
    digest = content_hash(files) + ("-nojava" if args.no_java else "")
    BUILD.mkdir(parents=True, exist_ok=True)
    up_to_date = STAMP.exists() and STAMP.read_text().strip() == digest and PY_OUT.exists()
    if up_to_date and (args.no_java or JAR.exists()) and not args.force:
        print(f"gen_lcm: {len(files)} types up to date")
        return 0
    generate_python(files)
    if not args.no_java:
        generate_java(files)
    STAMP.write_text(digest + "\n")
    jar_note = "" if args.no_java else f", {JAR.relative_to(ROOT)}"
    print(f"gen_lcm: generated {len(files)} types -> {PY_OUT.relative_to(ROOT)}/{jar_note}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
