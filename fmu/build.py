"""Build the Quadrotor FMI 2.0 Co-Simulation FMU from its C sources.

The FMU is compiled directly with the machine's C compiler (``$CC`` or ``cc``), zipped
together with its sources and cached under a directory keyed by a hash of the sources,
so that it is built only once per source revision.

The ModelVariables of ``modelDescription.xml`` are the one table of the FMU's variables: the
C header ``variables.h`` that ``fmi2Functions.c`` includes (GUID, value references, names,
start values) is generated from it at build time (:func:`variables_header`) and shipped with
the other sources.
"""

from __future__ import annotations

import hashlib
import math
import os
import re
import shlex
import shutil
import subprocess
import tempfile
import zipfile
from pathlib import Path
from typing import Any

import fmpy

__all__ = [
    "MODEL_IDENTIFIER",
    "VARIABLES_HEADER",
    "FmuBuildError",
    "build_fmu",
    "cache_root",
    "cached_fmu_path",
    "ensure_fmu",
    "fmi_headers_dir",
    "fmu_sources_dir",
    "source_hash",
    "variables_header",
]

MODEL_IDENTIFIER = "Quadrotor"

#: C translation units of the FMU (compiled in this order).
C_SOURCES: tuple[str, ...] = ("model.c", "fmi2Functions.c")
#: Project headers shipped with the sources.
C_HEADERS: tuple[str, ...] = ("model.h",)
#: The header generated from modelDescription.xml (shipped with the sources, never checked in).
VARIABLES_HEADER = "variables.h"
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
#: The causalities of the table, in the order their value references come, and the macro of
#: each one's first value reference in variables.h.
_FIRST_OF = {"output": "VR_STATE0", "input": "VR_INPUT0", "parameter": "VR_PARAM0"}
_C_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*", re.ASCII)
_GUID = re.compile(r"\{[0-9A-Fa-f-]+\}", re.ASCII)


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
    """(archive-relative name, path) of every file of the checkout that goes into the build."""
    src = fmu_sources_dir()
    hdr = fmi_headers_dir()
    files = [(_MODEL_DESCRIPTION, src / _MODEL_DESCRIPTION)]
    files += [(f"sources/{name}", src / name) for name in (*C_SOURCES, *C_HEADERS)]
    files.append((f"sources/{_BUILD_DESCRIPTION}", src / _BUILD_DESCRIPTION))
    files += [(f"sources/{name}", hdr / name) for name in FMI_HEADERS]
    return files


def _staged_files() -> list[tuple[str, bytes]]:
    """(archive-relative name, contents) of every file of the build, the generated header too."""
    files = []
    for name, path in _input_files():
        try:
            files.append((name, path.read_bytes()))
        except OSError as exc:
            raise FmuBuildError(f"FMU source file missing: {path}") from exc
    header = variables_header(fmu_sources_dir() / _MODEL_DESCRIPTION)
    files.append((f"sources/{VARIABLES_HEADER}", header.encode()))
    return files


def _table_problems(variables: list[Any]) -> list[str]:
    """What makes the ModelVariables unfit for fmi2Functions.c's flat array of doubles."""
    problems = []
    order = list(_FIRST_OF)
    rank = -1
    names: dict[str, str] = {}
    for index, v in enumerate(variables):
        if v.type != "Real":
            problems.append(f"{v.name} is of type {v.type} (only Real variables are served)")
        if v.valueReference != index:
            problems.append(f"{v.name} has value reference {v.valueReference}, expected "
                            f"{index} (0, 1, 2, ... in the order written)")
        if v.causality not in _FIRST_OF:
            problems.append(f"{v.name} has causality {v.causality} (only {', '.join(order)})")
        elif order.index(v.causality) < rank:
            problems.append(f"{v.name} ({v.causality}) comes after a {order[rank]}: the outputs "
                            "come first, then the inputs, then the parameters")
        else:
            rank = order.index(v.causality)
        if not _C_NAME.fullmatch(v.name):
            problems.append(f"{v.name!r} is not a C identifier")
        elif names.setdefault(v.name.upper(), v.name) != v.name:
            problems.append(f"{v.name} and {names[v.name.upper()]} are one VR_ name in C")
        if v.causality != "output" and (v.start is None or not math.isfinite(float(v.start))):
            problems.append(f"{v.name} ({v.causality}) needs a finite start value")
    missing = [c for c in order if c not in {v.causality for v in variables}]
    if missing:
        problems.append(f"the table has no {' and no '.join(missing)}")
    return problems


def variables_header(description: Path) -> str:
    """Generate the C header ``variables.h`` from the ModelVariables of a modelDescription.xml.

    The table's value references index one flat array of doubles per instance: they must be
    0, 1, 2, ... in the order written, the outputs first (the model's states), then the inputs,
    then the parameters, every variable a Real, the inputs and parameters with a finite start.

    Parameters
    ----------
    description
        The ``modelDescription.xml``.

    Returns
    -------
    str
        The header: ``QR_GUID``; ``VR_<NAME>`` for each variable; ``VR_STATE0``, ``VR_INPUT0``
        and ``VR_PARAM0``, the first output, input and parameter; ``NVR``, their number; and
        ``kNames`` and ``kStart``, each variable's name and start value (0 where it has none).

    Raises
    ------
    FmuBuildError
        If the description cannot be read, or its table is not one ``fmi2Functions.c`` can
        serve (every problem named).
    """
    try:
        md = fmpy.read_model_description(str(description), validate=False)
    except Exception as exc:  # FMPy raises what its XML parser raises
        raise FmuBuildError(f"Cannot read {description}: {exc}") from exc
    variables = list(md.modelVariables)
    problems = _table_problems(variables)
    if not _GUID.fullmatch(md.guid or ""):
        problems.append(f"the guid {md.guid!r} is not of the form {{hex digits and dashes}}")
    if problems:
        raise FmuBuildError(f"{description}: the ModelVariables cannot be served:\n  "
                            + "\n  ".join(problems))
    first = {}
    for v in reversed(variables):
        first[v.causality] = v.valueReference
    enum = [f"VR_{v.name.upper()} =" for v in variables]
    width = max(map(len, enum))
    lines = [
        f"/* {VARIABLES_HEADER}: the FMU's variables, generated by fmu/build.py from",
        f" * {_MODEL_DESCRIPTION} (their one table). Do not edit: edit the table. */",
        "#ifndef QUADROTOR_VARIABLES_H",
        "#define QUADROTOR_VARIABLES_H",
        "",
        f'#define QR_GUID "{md.guid}"',
        "",
        "/* Value references: the index of each variable in the instance's array of doubles. */",
        "enum {",
        *(f"    {left:<{width}} {v.valueReference}, /* {v.causality} */"
          for left, v in zip(enum, variables, strict=True)),
        "};",
        "",
        *(f"#define {macro} {first[causality]}u /* the first {causality} */"
          for causality, macro in _FIRST_OF.items()),
        f"#define NVR {len(variables)}u /* the number of variables */",
        "",
        "static const char *const kNames[NVR] = {",
        *(f'    "{v.name}",' for v in variables),
        "};",
        "",
        "/* The start values (0 where the table gives none: an output, whose state starts where",
        " * the parameters say). */",
        "static const double kStart[NVR] = {",
        *(f"    {0.0 if v.start is None else float(v.start)!r}, /* {v.name} */"
          for v in variables),
        "};",
        "",
        "#endif /* QUADROTOR_VARIABLES_H */",
        "",
    ]
    return "\n".join(lines)


def source_hash() -> str:
    """Hash the FMU sources (names and contents, the generated header too) and the flags.

    Returns
    -------
    str
        The first 16 hex digits of the SHA-256 digest.

    Raises
    ------
    FmuBuildError
        If a source file is missing, or the table of variables cannot be served.
    """
    digest = hashlib.sha256()
    for name, data in sorted(_staged_files()):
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
    platform: ``modelDescription.xml``, ``sources/`` (C files, headers, the generated
    ``variables.h`` and ``buildDescription.xml``) and ``binaries/<platform>/Quadrotor.<ext>``.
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
        for name, data in _staged_files():
            dest = stage / name
            dest.parent.mkdir(parents=True, exist_ok=True)
            dest.write_bytes(data)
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
