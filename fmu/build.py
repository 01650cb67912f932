"""Build the Quadrotor Co-Simulation FMU, FMI 2.0 or FMI 3.0, from its C sources.

One model (``model.c``) and one version-neutral instance (``instance.c``) under two API layers,
``fmi2Functions.c`` and ``fmi3Functions.c``, as modelica/Reference-FMUs builds each model for
both versions; what the layers share with those of the FMUs on the shared instance (the state
machine's modes, the FMI functions none of them provides) is in the headers of
``fmu/fmi_common`` (:data:`COMMON_HEADERS`), shipped with the other sources. The FMU is
compiled directly with the machine's C compiler (``$CC`` or ``cc``), zipped together with its
sources and cached under a directory keyed by a hash of the sources of its version, so that
each version is built only once per source revision.

The ModelVariables of the FMI 2.0 ``modelDescription.xml`` are the one table of the FMU's
variables: the C header ``variables.h`` that ``instance.c`` includes (GUID, value references,
names, start values) is generated from it at build time (:func:`variables_header`) and shipped
with the other sources, and so is the FMI 3.0 build's description
(:func:`fmu.fmi3_description.fmi3_model_description`) and each build's
``buildDescription.xml`` (:func:`build_description`).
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

from fmu.fmi3_description import TIME_NAME, fmi3_model_description

__all__ = [
    "COMMON_HEADERS",
    "FMI_VERSIONS",
    "MODEL_IDENTIFIER",
    "VARIABLES_HEADER",
    "FmuBuildError",
    "binary_path",
    "build_description",
    "build_fmu",
    "c_sources",
    "cache_root",
    "cached_fmu_path",
    "compile_library",
    "ensure_fmu",
    "fmi_common_dir",
    "fmi_headers_dir",
    "fmu_sources_dir",
    "source_build_description",
    "source_hash",
    "variables_header",
    "write_fmu_archive",
]

MODEL_IDENTIFIER = "Quadrotor"

#: The FMI versions the FMU is built for (2: FMI 2.0, 3: FMI 3.0 Co-Simulation).
FMI_VERSIONS: tuple[int, ...] = (2, 3)
#: C translation units both versions share: the model, and the instance knowing no FMI.
SHARED_SOURCES: tuple[str, ...] = ("model.c", "instance.c")
#: Each version's API layer over the instance.
API_SOURCES: dict[int, str] = {2: "fmi2Functions.c", 3: "fmi3Functions.c"}
#: Project headers shipped with the sources.
C_HEADERS: tuple[str, ...] = ("model.h", "instance.h")
#: Each version's headers of ``fmu/fmi_common``, which the plant's layers and instance share
#: with the FMUs on the shared instance (``fmu/fmi_instance``): the state machine's modes, and
#: the version's FMI functions that none of them provides.
COMMON_HEADERS: dict[int, tuple[str, ...]] = {
    2: ("fmi_modes.h", "fmi2_unsupported.h"),
    3: ("fmi_modes.h", "fmi3_unsupported.h"),
}
#: The header generated from modelDescription.xml (shipped with the sources, never checked in).
VARIABLES_HEADER = "variables.h"
#: Each version's standard headers, taken from FMPy's ``c-code`` directory.
FMI_HEADERS: dict[int, tuple[str, ...]] = {
    2: ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"),
    3: ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h"),
}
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


def fmi_common_dir() -> Path:
    """Return the directory of the headers the plant shares with the FMUs on the shared instance.

    Returns
    -------
    Path
        The ``fmu/fmi_common`` directory of this package (:data:`COMMON_HEADERS`).
    """
    return Path(__file__).resolve().parent / "fmi_common"


def fmi_headers_dir() -> Path:
    """Return the directory with the FMI 2.0 and 3.0 standard headers shipped by FMPy.

    Returns
    -------
    Path
        FMPy's ``c-code`` directory.
    """
    return Path(fmpy.__file__).resolve().parent / "c-code"


def _check_version(fmi_version: int) -> None:
    if fmi_version not in FMI_VERSIONS:
        raise FmuBuildError(f"FMI version {fmi_version!r} is not built: choose one of "
                            f"{', '.join(map(str, FMI_VERSIONS))}")


def c_sources(fmi_version: int = 2) -> tuple[str, ...]:
    """The C translation units of one version's build, in the order they are compiled.

    Parameters
    ----------
    fmi_version
        2 (FMI 2.0) or 3 (FMI 3.0).

    Returns
    -------
    tuple of str
        The shared sources, then the version's API layer.
    """
    _check_version(fmi_version)
    return (*SHARED_SOURCES, API_SOURCES[fmi_version])


def binary_path(fmi_version: int = 2, model_identifier: str = MODEL_IDENTIFIER) -> str:
    """Where the compiled library lies in the archive (FMI 3.0 names platforms by tuple).

    Parameters
    ----------
    fmi_version
        2 (``binaries/linux64/...``) or 3 (``binaries/x86_64-linux/...``).
    model_identifier
        The FMU's model identifier (the plant's by default).

    Returns
    -------
    str
        The archive-relative path of ``<model_identifier>.so`` (or ``.dylib``, ``.dll``).
    """
    _check_version(fmi_version)
    platform = fmpy.platform if fmi_version == 2 else fmpy.platform_tuple
    return f"binaries/{platform}/{model_identifier}{fmpy.sharedLibraryExtension}"


def build_description(fmi_version: int = 2) -> str:
    """The ``sources/buildDescription.xml`` of one version's build (its source files).

    Parameters
    ----------
    fmi_version
        2 or 3.

    Returns
    -------
    str
        The build description (FMI 3.0 format, which FMI 2.0.4 source FMUs use too).
    """
    return source_build_description(
        MODEL_IDENTIFIER, c_sources(fmi_version),
        f"The FMI {fmi_version}.0 build of the {MODEL_IDENTIFIER} source-code FMU (generated by "
        "fmu/build.py).")


def source_build_description(model_identifier: str, sources: tuple[str, ...] | list[str],
                             comment: str = "") -> str:
    """A ``buildDescription.xml``: one C99 build of ``sources`` (compiled together, linked
    with ``m``) for ``model_identifier``.

    Parameters
    ----------
    model_identifier : str
    sources : sequence of str
        The translation units, as named in ``sources/``.
    comment : str
        An XML comment to put first ("": none).

    Returns
    -------
    str
        The description (FMI 3.0 format, which FMI 2.0.4 source FMUs use too).
    """
    files = "".join(f'      <SourceFile name="{name}"/>\n' for name in sources)
    note = f"  <!-- {comment} -->\n" if comment else ""
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<fmiBuildDescription fmiVersion="3.0">\n'
        f"{note}"
        f'  <BuildConfiguration modelIdentifier="{model_identifier}">\n'
        '    <SourceFileSet language="C99">\n'
        f"{files}"
        "    </SourceFileSet>\n"
        '    <Library name="m"/>\n'
        "  </BuildConfiguration>\n"
        "</fmiBuildDescription>\n"
    )


def _input_files(fmi_version: int) -> list[tuple[str, Path]]:
    """(archive-relative name, path) of every file of the checkout that goes into the build."""
    src = fmu_sources_dir()
    common = fmi_common_dir()
    hdr = fmi_headers_dir()
    files = [(f"sources/{name}", src / name) for name in (*c_sources(fmi_version), *C_HEADERS)]
    files += [(f"sources/{name}", common / name) for name in COMMON_HEADERS[fmi_version]]
    files += [(f"sources/{name}", hdr / name) for name in FMI_HEADERS[fmi_version]]
    return files


def _model_description(fmi_version: int) -> bytes:
    """The build's modelDescription.xml: the FMI 2.0 table, or the FMI 3.0 one written from it."""
    path = fmu_sources_dir() / _MODEL_DESCRIPTION
    try:
        fmi2 = path.read_bytes()
    except OSError as exc:
        raise FmuBuildError(f"FMU source file missing: {path}") from exc
    if fmi_version == 2:
        return fmi2
    try:
        return fmi3_model_description(fmi2).encode()
    except ValueError as exc:
        raise FmuBuildError(f"{path} cannot be written as FMI 3.0: {exc}") from exc


def _staged_files(fmi_version: int) -> list[tuple[str, bytes]]:
    """(archive-relative name, contents) of every file of the build, the generated ones too."""
    files = [(_MODEL_DESCRIPTION, _model_description(fmi_version))]
    for name, path in _input_files(fmi_version):
        try:
            files.append((name, path.read_bytes()))
        except OSError as exc:
            raise FmuBuildError(f"FMU source file missing: {path}") from exc
    header = variables_header(fmu_sources_dir() / _MODEL_DESCRIPTION)
    files.append((f"sources/{VARIABLES_HEADER}", header.encode()))
    files.append((f"sources/{_BUILD_DESCRIPTION}", build_description(fmi_version).encode()))
    return files


def _table_problems(variables: list[Any]) -> list[str]:
    """What makes the ModelVariables unfit for instance.c's flat array of doubles."""
    problems = []
    order = list(_FIRST_OF)
    rank = -1
    names: dict[str, str] = {}
    for index, v in enumerate(variables):
        if v.type not in ("Real", "Float64"):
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


def _time_problems(md: Any, variables: list[Any]) -> list[str]:
    """An FMI 3.0 description has one independent variable, time, after the table's last."""
    independent = [v for v in md.modelVariables if v.causality == "independent"]
    if md.fmiVersion == "2.0":
        return [f"{v.name} is independent (FMI 2.0: time is no variable)" for v in independent]
    if [(v.name, v.valueReference) for v in independent] != [(TIME_NAME, len(variables))]:
        return [f"the independent variables are {[(v.name, v.valueReference) for v in independent]}"
                f", expected [({TIME_NAME!r}, {len(variables)})] (FMI 3.0: time after the table)"]
    return []


def variables_header(description: Path) -> str:
    """Generate the C header ``variables.h`` from the ModelVariables of a modelDescription.xml.

    The table's value references index one flat array of doubles per instance: they must be
    0, 1, 2, ... in the order written, the outputs first (the model's states), then the inputs,
    then the parameters, every variable a Real, the inputs and parameters with a finite start.
    An FMI 3.0 description (the generated one) gives the same header: its Float64 variables are
    the table, and its independent variable ``time`` has the value reference ``VR_TIME``.

    Parameters
    ----------
    description
        The ``modelDescription.xml`` (FMI 2.0, the table; or FMI 3.0), or an FMU holding one.

    Returns
    -------
    str
        The header: ``QR_GUID``; ``VR_<NAME>`` for each variable; ``VR_STATE0``, ``VR_INPUT0``
        and ``VR_PARAM0``, the first output, input and parameter; ``NVR``, their number;
        ``VR_TIME`` (= ``NVR``), time in the FMI 3.0 description; and ``kNames`` and
        ``kStart``, each variable's name and start value (0 where it has none).

    Raises
    ------
    FmuBuildError
        If the description cannot be read, or its table is not one ``instance.c`` can serve
        (every problem named).
    """
    try:
        md = fmpy.read_model_description(str(description), validate=False)
    except Exception as exc:  # FMPy raises what its XML parser raises
        raise FmuBuildError(f"Cannot read {description}: {exc}") from exc
    variables = [v for v in md.modelVariables if v.causality != "independent"]
    problems = _time_problems(md, variables) + _table_problems(variables)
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
        "#define VR_TIME NVR /* time, the independent variable of the FMI 3.0 description */",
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


def source_hash(fmi_version: int = 2) -> str:
    """Hash one version's FMU sources (names and contents, the generated files too) and flags.

    Parameters
    ----------
    fmi_version
        2 or 3: the two builds hash different files (and their version), so they are cached
        apart.

    Returns
    -------
    str
        The first 16 hex digits of the SHA-256 digest.

    Raises
    ------
    FmuBuildError
        If a source file is missing, or the table of variables cannot be served.
    """
    digest = hashlib.sha256(f"fmi{fmi_version}\0".encode())
    for name, data in sorted(_staged_files(fmi_version)):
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


def compile_library(sources_dir: Path, library: Path, sources: tuple[str, ...],
                    cflags: tuple[str, ...] | None = None,
                    libs: tuple[str, ...] | None = None) -> None:
    """Compile C translation units into a shared library with the machine's compiler.

    Parameters
    ----------
    sources_dir
        The directory holding the sources and their headers (it is the include path).
    library
        The shared library to write.
    sources
        The translation units (names in ``sources_dir``), in the order they are compiled.
    cflags, libs
        The compiler flags (they must make a shared library) and the libraries to link
        (default: the plant's :data:`CFLAGS` and :data:`LIBS`).

    Raises
    ------
    FmuBuildError
        No C compiler, or the compile failed (the message carries the compiler's stderr).
    """
    compiler = _find_compiler()
    cmd = [
        *compiler,
        *(CFLAGS if cflags is None else cflags),
        f"-I{sources_dir}",
        "-o",
        str(library),
        *(str(sources_dir / name) for name in sources),
        *(LIBS if libs is None else libs),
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


def _compile(stage: Path, library: Path, sources: tuple[str, ...]) -> None:
    """Compile the staged ``sources/`` directory's ``sources`` into ``library``."""
    compile_library(stage / "sources", library, sources)


def write_fmu_archive(stage: Path, target: Path) -> None:
    """Zip every file below ``stage`` into ``target`` with reproducible metadata.

    Parameters
    ----------
    stage
        The FMU's files as they lie in the archive (``modelDescription.xml``, ``binaries/``,
        ``sources/``).
    target
        The ``.fmu`` to write (the archive depends on the files' names and contents only).
    """
    files = sorted(p for p in stage.rglob("*") if p.is_file())
    with zipfile.ZipFile(target, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for path in files:
            info = zipfile.ZipInfo(path.relative_to(stage).as_posix(), date_time=_ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            zf.writestr(info, path.read_bytes())


def cached_fmu_path(cache_dir: Path | None = None, fmi_version: int = 2) -> Path:
    """Where the FMU of the current sources is (or will be) cached: ``<cache>/fmu/<hash>/``.

    Parameters
    ----------
    cache_dir
        Cache root (see :func:`cache_root`).
    fmi_version
        2 or 3 (each version's build has its own hash, so its own directory).

    Returns
    -------
    Path
        ``<cache>/fmu/<source_hash(fmi_version)>/Quadrotor.fmu``.
    """
    return cache_root(cache_dir) / "fmu" / source_hash(fmi_version) / _FMU_NAME


def build_fmu(force: bool = False, cache_dir: Path | None = None, fmi_version: int = 2) -> Path:
    """Build the Quadrotor FMU of one FMI version (or return the cached one).

    The FMU is a source-code FMU that also carries the compiled binary for the current
    platform: ``modelDescription.xml``, ``sources/`` (C files, headers, those of
    ``fmu/fmi_common`` too, the generated ``variables.h`` and ``buildDescription.xml``) and
    the library under ``binaries/`` (:func:`binary_path`). It is built in a temporary
    directory and moved into place atomically, so that concurrent processes never observe a
    partially written FMU.

    Parameters
    ----------
    force
        Rebuild even if a cached FMU for the current sources exists.
    cache_dir
        Cache root; defaults to ``$FORMATION_SIL_CACHE`` or ``~/.cache/formation-sil``.
    fmi_version
        2 (FMI 2.0 Co-Simulation, the default) or 3 (FMI 3.0 Co-Simulation).

    Returns
    -------
    Path
        Path of ``<cache>/fmu/<source hash>/Quadrotor.fmu``.

    Raises
    ------
    FmuBuildError
        If the version is not 2 or 3, no C compiler is available or compilation fails (the
        message contains the compiler's stderr).
    """
    target = cached_fmu_path(cache_dir, fmi_version)
    target_dir = target.parent
    if target.is_file() and not force:
        return target

    target_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=".build-", dir=target_dir) as tmp:
        stage = Path(tmp) / "fmu"
        for name, data in _staged_files(fmi_version):
            dest = stage / name
            dest.parent.mkdir(parents=True, exist_ok=True)
            dest.write_bytes(data)
        library = stage / binary_path(fmi_version)
        library.parent.mkdir(parents=True)
        _compile(stage, library, c_sources(fmi_version))
        partial = Path(tmp) / _FMU_NAME
        write_fmu_archive(stage, partial)
        os.replace(partial, target)  # atomic on the same file system
    return target


def ensure_fmu(fmi_version: int = 2) -> Path:
    """Return the path of the FMU, building it on first use.

    Parameters
    ----------
    fmi_version
        2 (the default) or 3.

    Returns
    -------
    Path
        Path of the cached ``Quadrotor.fmu`` of that version for the current sources.
    """
    return build_fmu(fmi_version=fmi_version)
