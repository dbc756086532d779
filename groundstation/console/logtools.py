"""The project's tlogs in pymavlink's and MAVProxy's tools: the dialect ``uavf_all`` (common + the project's messages).

The ground link's dialect (``onboard/link/dialect/uavf.xml``) includes a trimmed subset of common.xml;
a standard tool needs the project's messages *beside the whole common dialect* (a vehicle tlog holds
ATTITUDE, GLOBAL_POSITION_INT, ...).  ``uavf_all.xml`` is ``uavf.xml`` with its include pointed at
pymavlink's own ``common.xml`` (the project's enums and messages copied unchanged, so every CRC extra
is the ground link's), next to copies of ``common.xml``/``standard.xml``/``minimal.xml``.

Two ways to use it::

    # 1. pymavlink's own search path: MDEF names a message_definitions directory
    python -m groundstation.console.logtools mdef ~/uavf_mdef
    MAVLINK20=1 MDEF=~/uavf_mdef mavlogdump.py --dialect uavf_all gcs_link1.tlog
    #    (pymavlink generates the module once, into its own dialects/v20 directory: it must be writable)

    # 2. nothing written into pymavlink: the module generated into a cache directory and registered in-process
    python -m groundstation.console.logtools mavlogdump gcs_link1.tlog --types UAVF_STATE_ENU

Either way ``UAVF_STATE_ENU``, ``UAVF_MAP_ANNOUNCE``, ... are decoded by name instead of ``UNKNOWN_43005``.
(The frames are signed; pymavlink reads them without the key, as it does any signed log.)
"""

from __future__ import annotations

import contextlib
import os
import re
import runpy
import shutil
import sys
import types
from pathlib import Path

__all__ = ["DIALECT", "write_mdef", "dialect_module", "run_mavlogdump", "main"]

#: The dialect's name for ``--dialect``.
DIALECT = "uavf_all"
_STANDARD = ("common.xml", "standard.xml", "minimal.xml")


def _pymavlink_xml_dir() -> Path:
    import pymavlink

    return Path(pymavlink.__file__).resolve().parent / "dialects" / "v20"


def _project_xml() -> Path:
    from onboard.link.dialect.generate import XML_PATH

    return Path(XML_PATH)


def uavf_all_xml() -> str:
    """``uavf.xml`` with its include replaced by ``common.xml`` (nothing else changed)."""
    text = _project_xml().read_text(encoding="utf-8")
    new, n = re.subn(r"<include>\s*[^<]*\s*</include>", "<include>common.xml</include>", text, count=1)
    if n != 1:
        new = text.replace("<mavlink>", "<mavlink>\n  <include>common.xml</include>", 1)
    return new


def write_mdef(directory: str | Path) -> Path:
    """Write ``DIRECTORY/v1.0/{uavf_all,common,standard,minimal}.xml`` (pymavlink's ``MDEF`` layout); returns DIRECTORY."""
    root = Path(directory).expanduser()
    v1 = root / "v1.0"
    v1.mkdir(parents=True, exist_ok=True)
    std = _pymavlink_xml_dir()
    for name in _STANDARD:
        shutil.copyfile(std / name, v1 / name)
    (v1 / f"{DIALECT}.xml").write_text(uavf_all_xml(), encoding="utf-8")
    return root


def _cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "uavf" / "mavlink"


def dialect_module(cache: str | Path | None = None) -> types.ModuleType:
    """The generated ``uavf_all`` module, registered as ``pymavlink.dialects.v20.uavf_all`` in this process.

    Generated with pymavlink's mavgen (MAVLink 2, Python 3) into ``cache`` (default
    ``~/.cache/uavf/mavlink``) when missing or older than ``uavf.xml``.
    """
    import importlib.util

    import pymavlink.dialects.v20 as v20
    from pymavlink.generator import mavgen, mavparse

    name = f"pymavlink.dialects.v20.{DIALECT}"
    if name in sys.modules:
        return sys.modules[name]
    cache_dir = Path(cache) if cache is not None else _cache_dir()
    py = cache_dir / f"{DIALECT}.py"
    if not py.exists() or py.stat().st_mtime < _project_xml().stat().st_mtime:
        mdef = write_mdef(cache_dir / "mdef")
        opts = mavgen.Opts(str(py), wire_protocol=mavparse.PROTOCOL_2_0, language="Python3", validate=False)
        with contextlib.redirect_stdout(sys.stderr):  # mavgen's chatter must not mix with a dump on stdout
            ok = mavgen.mavgen(opts, [str(mdef / "v1.0" / f"{DIALECT}.xml")])
        if not ok:
            raise RuntimeError(f"mavgen could not generate {py}")
    spec = importlib.util.spec_from_file_location(name, py)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    setattr(v20, DIALECT, mod)
    return mod


def run_mavlogdump(args: list[str]) -> int:
    """pymavlink's ``mavlogdump.py`` with ``--dialect uavf_all`` (registered in-process first); its exit status."""
    os.environ["MAVLINK20"] = "1"
    import importlib.util

    dialect_module()
    spec = importlib.util.find_spec("pymavlink.tools.mavlogdump")  # located, not imported (it parses sys.argv)
    if spec is None or spec.origin is None:
        print("pymavlink's mavlogdump.py is not installed", file=sys.stderr)
        return 1
    script = spec.origin
    argv = sys.argv
    sys.argv = [script, "--dialect", DIALECT, *args]
    try:
        runpy.run_path(script, run_name="__main__")
    except SystemExit as exc:
        return int(exc.code or 0) if not isinstance(exc.code, str) else 1
    finally:
        sys.argv = argv
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m groundstation.console.logtools mdef DIR | mavlogdump ARGS...``"""
    a = list(sys.argv[1:] if argv is None else argv)
    if len(a) == 2 and a[0] == "mdef":
        root = write_mdef(a[1])
        print(f"wrote {root / 'v1.0' / (DIALECT + '.xml')}; use: MAVLINK20=1 MDEF={root} mavlogdump.py --dialect {DIALECT} FILE")
        return 0
    if a and a[0] == "mavlogdump":
        return run_mavlogdump(a[1:])
    print("usage: python -m groundstation.console.logtools mdef DIR | mavlogdump [mavlogdump.py options] FILE",
          file=sys.stderr)
    return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
