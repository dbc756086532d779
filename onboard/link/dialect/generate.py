"""Regenerate :mod:`onboard.link.dialect.uavf_mavlink` from ``uavf.xml`` with pymavlink's mavgen.

Usage::

    python -m onboard.link.dialect.generate          # rewrite uavf_mavlink.py
    python -m onboard.link.dialect.generate --check  # exit 1 if the committed module is out of date

``uavf.xml`` includes ``uavf_common.xml``: the subset of pymavlink's
``common.xml`` (with ``standard.xml`` and ``minimal.xml``) that the ground link
uses -- the messages in :data:`STANDARD_MESSAGES`, the enums their fields name,
and of ``MAV_CMD`` only :data:`STANDARD_COMMANDS`.  The subset is cut from the
installed pymavlink's XML (:func:`standard_subset_xml`, elements copied
verbatim, so every message's CRC extra is the standard one) into a temporary
directory beside a copy of ``uavf.xml``, and mavgen runs there.  The whole
common dialect would be 1.8 MB of generated Python and about 10 MB of resident
memory in every onboard process; the subset is a few percent of that.  A
standard message outside the subset arrives as an unknown id (counted, dropped,
as any unknown message).  The result depends on the pymavlink version; the
committed module records it.
"""

from __future__ import annotations

import argparse
import re
import shutil
import sys
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

__all__ = ["XML_PATH", "MODULE_PATH", "STANDARD_MESSAGES", "STANDARD_COMMANDS", "standard_subset_xml",
           "generate_source", "main"]

HERE = Path(__file__).resolve().parent
XML_PATH = HERE / "uavf.xml"
MODULE_PATH = HERE / "uavf_mavlink.py"
_STANDARD = ("common.xml", "standard.xml", "minimal.xml")
SUBSET_NAME = "uavf_common.xml"

#: Standard messages of the ground link (docs/groundlink.md): liveness, time, events,
#: commands, the mission protocol's messages the codec classifies, the radio's status.
STANDARD_MESSAGES: tuple[str, ...] = (
    "HEARTBEAT", "SET_MODE", "COMMAND_LONG", "COMMAND_INT", "COMMAND_ACK",
    "MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_REQUEST_INT", "MISSION_ACK", "MISSION_CLEAR_ALL",
    "TIMESYNC", "STATUSTEXT", "RADIO_STATUS",
)
#: The standard ``MAV_CMD`` entries kept (the project's own are in uavf.xml).
STANDARD_COMMANDS: tuple[str, ...] = (
    "MAV_CMD_MISSION_START", "MAV_CMD_NAV_TAKEOFF", "MAV_CMD_NAV_LAND", "MAV_CMD_NAV_RETURN_TO_LAUNCH",
    "MAV_CMD_DO_SET_MODE", "MAV_CMD_COMPONENT_ARM_DISARM", "MAV_CMD_REQUEST_MESSAGE",
    "MAV_CMD_SET_MESSAGE_INTERVAL",
)


def standard_subset_xml(std_dir: Path, messages: tuple[str, ...] = STANDARD_MESSAGES,
                        commands: tuple[str, ...] = STANDARD_COMMANDS) -> str:
    """The ``uavf_common.xml`` text: ``messages`` and the enums they use, cut from ``std_dir``'s XML.

    Enums are kept if a kept message's field names them (``enum=`` or
    ``display``-less bitmask enums alike), plus ``MAV_CMD`` with only ``commands``.
    Raises ``ValueError`` if a requested message or command does not exist.
    """
    msgs: dict[str, ET.Element] = {}
    enums: dict[str, ET.Element] = {}
    for name in _STANDARD:
        root = ET.parse(std_dir / name).getroot()
        for m in root.iter("message"):
            msgs.setdefault(m.get("name", ""), m)
        for e in root.iter("enum"):
            if e.get("name", "") in enums:  # an enum split over files: merge the entries
                enums[e.get("name", "")].extend(list(e.findall("entry")))
            else:
                enums[e.get("name", "")] = e
    missing = [m for m in messages if m not in msgs]
    if missing:
        raise ValueError(f"not in pymavlink's common.xml: {missing}")
    used = {"MAV_CMD"} | {f.get("enum", "") for m in messages for f in msgs[m].iter("field")} - {""}
    out = ET.Element("mavlink")
    ET.SubElement(out, "version").text = "3"
    ET.SubElement(out, "dialect").text = "0"
    e_out = ET.SubElement(out, "enums")
    for name in sorted(used):
        e = enums[name]
        if name == "MAV_CMD":
            kept = [x for x in e.findall("entry") if x.get("name") in commands]
            if len(kept) != len(commands):
                raise ValueError(f"MAV_CMD entries missing: {set(commands) - {x.get('name') for x in kept}}")
            e = ET.Element("enum", e.attrib)
            e.extend(kept)
        e_out.append(e)
    m_out = ET.SubElement(out, "messages")
    for name in sorted(messages, key=lambda n: int(msgs[n].get("id", "0"))):
        m_out.append(msgs[name])
    ET.indent(out)
    return '<?xml version="1.0"?>\n' + ET.tostring(out, encoding="unicode") + "\n"


def generate_source(xml_path: Path = XML_PATH) -> str:
    """Run mavgen (MAVLink 2, Python 3) on ``xml_path``; return the module source."""
    import pymavlink
    from pymavlink.generator import mavgen

    std_dir = Path(pymavlink.__file__).resolve().parent / "dialects" / "v20"
    with tempfile.TemporaryDirectory(prefix="uavf_mavgen_") as tmp:
        t = Path(tmp)
        (t / SUBSET_NAME).write_text(standard_subset_xml(std_dir))
        shutil.copy(xml_path, t / "uavf.xml")
        out = t / "uavf_mavlink.py"
        opts = mavgen.Opts(str(out), wire_protocol="2.0", language="Python3", validate=True)
        ok = mavgen.mavgen(opts, [str(t / "uavf.xml")])
        if ok is False or not out.exists():
            raise RuntimeError(f"mavgen failed on {xml_path}")
        src = out.read_text()
        # Make the output independent of the temporary directory.
        src = src.replace(str(t) + "/", "").replace(str(t), "")
    version = getattr(pymavlink, "__version__", "unknown")
    header = f"# Generated by `python -m onboard.link.dialect.generate` (pymavlink {version}); do not edit.\n"
    src = re.sub(r"[ \t]+\n", "\n", src)
    return header + src


def main(argv: list[str] | None = None) -> int:
    """Command-line entry: regenerate, or ``--check`` that the committed module is current."""
    parser = argparse.ArgumentParser(prog="python -m onboard.link.dialect.generate", description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="compare instead of writing; exit 1 on a difference")
    args = parser.parse_args(argv)
    src = generate_source()
    if args.check:
        same = MODULE_PATH.exists() and MODULE_PATH.read_text() == src
        print(f"{MODULE_PATH}: {'up to date' if same else 'OUT OF DATE (run python -m onboard.link.dialect.generate)'}")
        return 0 if same else 1
    MODULE_PATH.write_text(src)
    print(f"wrote {MODULE_PATH} ({len(src)} characters)")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
