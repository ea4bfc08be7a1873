"""Gripper models as ROS description packages ship them (docs/grippers.md, "Models from ROS
description packages"): a package is a folder holding a ``package.xml`` that names it; models are
URDF or xacro files in it; meshes are named by ``package://PKG/...`` URLs; xacro's ``$(find PKG)``
is the package's folder.

- :func:`package_root`: the package a file lies in (the nearest folder above it holding a
  ``package.xml``) and its name;
- :func:`package_folders`: the spec's ``packages`` mapping (name → folder, relative to the spec
  file), plus the package that holds the model;
- :func:`resolve_package_url`: a ``package://PKG/rest`` URL as a file;
- :func:`compile_xacro`: a ``.xacro`` file compiled to URDF text by ROS's own xacro processor (the
  PyPI ``xacro`` package, pure Python, no ROS installation needed), with ``$(arg NAME)`` values from
  the spec's ``args`` and ``$(find PKG)`` answered from the package folders.

Everything here fails with :class:`~qdgset.errors.ConfigError`, one line naming what is missing.
"""

from __future__ import annotations

import os
import threading
import xml.etree.ElementTree as ET
from pathlib import Path

from qdgset.errors import ConfigError

#: xacro keeps its state (the include stack, the argument table, the ``find`` function) in module
#: globals: one compilation at a time.
_XACRO_LOCK = threading.Lock()


def is_xacro(path: str | os.PathLike) -> bool:
    """True for a xacro source (``*.xacro``, e.g. ``robot.urdf.xacro``)."""
    return str(path).lower().endswith(".xacro")


def package_root(path: str | os.PathLike) -> tuple[str, Path] | None:
    """(name, folder) of the ROS package holding ``path``: the nearest folder at or above it with a
    ``package.xml``, its name read from that file's ``<name>``; None where there is none."""
    p = Path(path).resolve()
    for folder in ([p] if p.is_dir() else []) + list(p.parents):
        manifest = folder / "package.xml"
        if manifest.is_file():
            try:
                name = (ET.parse(manifest).getroot().findtext("name") or "").strip()
            except ET.ParseError as exc:
                raise ConfigError(f"{manifest}: not valid XML ({exc})") from exc
            if not name:
                raise ConfigError(f"{manifest}: no <name> in this package manifest")
            return name, folder
    return None


def package_folders(packages, spec_path: Path, model_path: Path | None = None) -> dict[str, Path]:
    """Package name → folder: the spec's ``packages`` mapping (folders relative to the spec file)
    and, unless it names the same package, the package that holds ``model_path``."""
    out: dict[str, Path] = {}
    if packages is None:
        packages = {}
    if not isinstance(packages, dict):
        raise ConfigError(f"{spec_path}: field 'packages' must map package names to folders, got {packages!r}")
    for name, folder in packages.items():
        if not (isinstance(name, str) and name and isinstance(folder, str) and folder):
            raise ConfigError(f"{spec_path}: field 'packages' must map package names to folders, got {name!r}: {folder!r}")
        f = (spec_path.parent / os.path.expanduser(folder)).resolve()
        if not f.is_dir():
            raise ConfigError(f"{spec_path}: field 'packages': {name}: folder {f} not found")
        out[name] = f
    if model_path is not None:
        own = package_root(model_path)
        if own is not None and own[0] not in out:
            out[own[0]] = own[1]
    return out


def resolve_package_url(url: str, packages: dict[str, Path], where: str) -> Path:
    """The file a ``package://PKG/rest`` URL names, from the package folders. Raises ConfigError
    naming the package when it is not mapped, and the file when it is not there."""
    rest = url[len("package://"):]
    pkg, _, rel = rest.partition("/")
    if pkg not in packages:
        raise ConfigError(f"{where}: {url!r} names package {pkg!r}, which is not known: give its folder in the "
                          f"spec's field 'packages' (known: {', '.join(sorted(packages)) or 'none'})")
    f = packages[pkg] / rel
    if not f.is_file():
        raise ConfigError(f"{where}: {url!r}: {f} not found")
    return f


def _args(args, spec_path: Path) -> dict[str, str]:
    """The spec's ``args`` as xacro wants them (strings; booleans as ``true``/``false``)."""
    if args is None:
        return {}
    if not isinstance(args, dict):
        raise ConfigError(f"{spec_path}: field 'args' must map xacro argument names to values, got {args!r}")
    out = {}
    for k, v in args.items():
        if not isinstance(k, str) or isinstance(v, (dict, list)) or v is None:
            raise ConfigError(f"{spec_path}: field 'args': {k!r} must be a name with a plain value, got {v!r}")
        out[k] = ("true" if v else "false") if isinstance(v, bool) else str(v)
    return out


def compile_xacro(path: Path, args, packages: dict[str, Path], spec_path: Path) -> str:
    """The URDF text of the xacro file ``path``: ``$(arg NAME)`` from ``args`` (the spec's field),
    ``$(find PKG)`` from ``packages``. Raises ConfigError with xacro's own message on a bad file."""
    import xacro  # the ROS project's processor: imported only for xacro models
    from xacro import substitution_args

    mappings = _args(args, spec_path)
    unknown: list[str] = []

    def find(pkg: str) -> str:
        if pkg in packages:
            return str(packages[pkg])
        unknown.append(pkg)
        raise KeyError(pkg)

    with _XACRO_LOCK:
        saved = substitution_args._eval_find, substitution_args._eval_dict.get("find")
        # xacro asks ROS's package index (ament) for $(find PKG): answer from the spec's folders.
        substitution_args._eval_find = find
        substitution_args._eval_dict["find"] = find
        try:
            text = xacro.process_file(str(path), mappings=mappings).toxml()
        except Exception as exc:  # xacro wraps every failure (its own, XML, I/O) in its exceptions
            if unknown:
                raise ConfigError(f"{spec_path}: $(find {unknown[0]}) in {path.name}: package {unknown[0]!r} is not known: give "
                                  f"its folder in field 'packages' (known: {', '.join(sorted(packages)) or 'none'})") from None
            where = getattr(xacro, "filestack", None) or [path]
            msg = " ".join(str(exc).split()) or type(exc).__name__
            raise ConfigError(f"{spec_path}: xacro cannot compile {path.name} ({msg}; in {Path(str(where[-1])).name})") from None
        finally:
            substitution_args._eval_find = saved[0]
            substitution_args._eval_dict["find"] = saved[1]
    return text
