"""Build the Quadrotor FMI 2.0 Co-Simulation FMU from its C sources.

The FMU is compiled directly with the machine's C compiler (``$CC`` or ``cc``), zipped
together with its sources and cached under a directory keyed by a hash of the sources,
so that it is built only once per source revision.
"""

from __future__ import annotations

import hashlib
import os
import shlex
import shutil
import subprocess
import tempfile
import zipfile
from pathlib import Path

import fmpy

__all__ = [
    "MODEL_IDENTIFIER",
    "FmuBuildError",
    "build_fmu",
    "cache_root",
    "cached_fmu_path",
    "ensure_fmu",
    "fmi_headers_dir",
    "fmu_sources_dir",
    "source_hash",
]

MODEL_IDENTIFIER = "Quadrotor"

#: C translation units of the FMU (compiled in this order).
C_SOURCES: tuple[str, ...] = ("model.c", "fmi2Functions.c")
#: Project headers shipped with the sources.
C_HEADERS: tuple[str, ...] = ("model.h",)
#: FMI 2.0 standard headers, taken from FMPy's ``c-code`` directory.
FMI_HEADERS: tuple[str, ...] = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
#: Compiler flags; part of the source hash so that a change triggers a rebuild.
CFLAGS: tuple[str, ...] = (
    "-std=c99",
    "-O2",
    "-fPIC",
    "-shared",
    "-fvisibility=hidden",
    "-Wall",
    "-Wextra",
    "-Wpedantic",
    "-Werror",
)
LIBS: tuple[str, ...] = ("-lm",)

_MODEL_DESCRIPTION = "modelDescription.xml"
_BUILD_DESCRIPTION = "buildDescription.xml"
_FMU_NAME = f"{MODEL_IDENTIFIER}.fmu"
# Fixed timestamp so that the archive only depends on its contents.
_ZIP_DATE = (2024, 1, 1, 0, 0, 0)


class FmuBuildError(RuntimeError):
    """Raised when the FMU cannot be built (no compiler, compiler error, ...)."""


def fmu_sources_dir() -> Path:
    """Return the directory holding the FMU's C sources and XML descriptions.

    Returns
    -------
    Path
        The ``fmu/quadrotor`` directory of this package.
    """
    return Path(__file__).resolve().parent / "quadrotor"


def fmi_headers_dir() -> Path:
    """Return the directory with the FMI 2.0 standard headers shipped by FMPy.

    Returns
    -------
    Path
        FMPy's ``c-code`` directory.
    """
    return Path(fmpy.__file__).resolve().parent / "c-code"


def _input_files() -> list[tuple[str, Path]]:
    """(archive-relative name, path) of every file that goes into the build."""
    src = fmu_sources_dir()
    hdr = fmi_headers_dir()
    files = [(_MODEL_DESCRIPTION, src / _MODEL_DESCRIPTION)]
    files += [(f"sources/{name}", src / name) for name in (*C_SOURCES, *C_HEADERS)]
    files.append((f"sources/{_BUILD_DESCRIPTION}", src / _BUILD_DESCRIPTION))
    files += [(f"sources/{name}", hdr / name) for name in FMI_HEADERS]
    return files


def source_hash() -> str:
    """Hash the FMU sources (names and contents) and the compiler flags.

    Returns
    -------
    str
        The first 16 hex digits of the SHA-256 digest.

    Raises
    ------
    FmuBuildError
        If a source file is missing.
    """
    digest = hashlib.sha256()
    for name, path in sorted(_input_files()):
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise FmuBuildError(f"FMU source file missing: {path}") from exc
        digest.update(name.encode())
        digest.update(b"\0")
        digest.update(len(data).to_bytes(8, "little"))
        digest.update(data)
    digest.update(" ".join((*CFLAGS, *LIBS)).encode())
    return digest.hexdigest()[:16]


def cache_root(cache_dir: Path | None = None) -> Path:
    """Return the cache directory used for built FMUs.

    Parameters
    ----------
    cache_dir
        Explicit cache directory; if None, ``$FORMATION_SIL_CACHE`` or
        ``~/.cache/formation-sil`` is used.

    Returns
    -------
    Path
        The cache root (FMUs live in ``<root>/fmu/<hash>/Quadrotor.fmu``).
    """
    if cache_dir is not None:
        return Path(cache_dir)
    env = os.environ.get("FORMATION_SIL_CACHE")
    if env:
        return Path(env)
    return Path.home() / ".cache" / "formation-sil"


def _find_compiler() -> list[str]:
    """Return the compiler command (``$CC`` may contain extra words, e.g. ``ccache gcc``)."""
    env = os.environ.get("CC", "").strip()
    candidates = [shlex.split(env)] if env else [["cc"], ["gcc"], ["clang"]]
    for cmd in candidates:
        if cmd and shutil.which(cmd[0]):
            return cmd
    if env:
        raise FmuBuildError(f"C compiler from $CC not found: {env!r}")
    raise FmuBuildError(
        "No C compiler found (tried cc, gcc, clang). Install one or set $CC to build the FMU."
    )


def _compile(stage: Path, library: Path) -> None:
    """Compile the staged ``sources/`` directory into ``library``."""
    compiler = _find_compiler()
    sources_dir = stage / "sources"
    cmd = [
        *compiler,
        *CFLAGS,
        f"-I{sources_dir}",
        "-o",
        str(library),
        *(str(sources_dir / name) for name in C_SOURCES),
        *LIBS,
    ]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    except OSError as exc:
        raise FmuBuildError(f"Could not run the C compiler {compiler[0]!r}: {exc}") from exc
    if proc.returncode != 0:
        raise FmuBuildError(
            f"Compiling the FMU failed (exit code {proc.returncode}):\n"
            f"$ {shlex.join(cmd)}\n{proc.stderr.strip()}"
        )


def _write_zip(stage: Path, target: Path) -> None:
    """Zip every file below ``stage`` into ``target`` with reproducible metadata."""
    files = sorted(p for p in stage.rglob("*") if p.is_file())
    with zipfile.ZipFile(target, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for path in files:
            info = zipfile.ZipInfo(path.relative_to(stage).as_posix(), date_time=_ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            zf.writestr(info, path.read_bytes())


def cached_fmu_path(cache_dir: Path | None = None) -> Path:
    """Where the FMU of the current sources is (or will be) cached: ``<cache>/fmu/<hash>/``."""
    return cache_root(cache_dir) / "fmu" / source_hash() / _FMU_NAME


def build_fmu(force: bool = False, cache_dir: Path | None = None) -> Path:
    """Build the Quadrotor FMU (or return the cached one).

    The FMU is a source-code FMU that also carries the compiled binary for the current
    platform: ``modelDescription.xml``, ``sources/`` (C files, headers and
    ``buildDescription.xml``) and ``binaries/<platform>/Quadrotor.<ext>``.
    It is built in a temporary directory and moved into place atomically, so that
    concurrent processes never observe a partially written FMU.

    Parameters
    ----------
    force
        Rebuild even if a cached FMU for the current sources exists.
    cache_dir
        Cache root; defaults to ``$FORMATION_SIL_CACHE`` or ``~/.cache/formation-sil``.

    Returns
    -------
    Path
        Path of ``<cache>/fmu/<source hash>/Quadrotor.fmu``.

    Raises
    ------
    FmuBuildError
        If no C compiler is available or compilation fails (the message contains the
        compiler's stderr).
    """
    target = cached_fmu_path(cache_dir)
    target_dir = target.parent
    if target.is_file() and not force:
        return target

    target_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=".build-", dir=target_dir) as tmp:
        stage = Path(tmp) / "fmu"
        for name, path in _input_files():
            dest = stage / name
            dest.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(path, dest)
        binary_dir = stage / "binaries" / fmpy.platform
        binary_dir.mkdir(parents=True)
        _compile(stage, binary_dir / f"{MODEL_IDENTIFIER}{fmpy.sharedLibraryExtension}")
        partial = Path(tmp) / _FMU_NAME
        _write_zip(stage, partial)
        os.replace(partial, target)  # atomic on the same file system
    return target


def ensure_fmu() -> Path:
    """Return the path of the FMU, building it on first use.

    Returns
    -------
    Path
        Path of the cached ``Quadrotor.fmu`` for the current sources.
    """
    return build_fmu()
