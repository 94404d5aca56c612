"""What rosbag2 writes about a message type into MCAP: the ros2msg schema text of an installed type (its .msg
text, then each dependency once, depth first, after a separator line) and its type hash (RIHS01), both from
the installed interface package."""
from __future__ import annotations

import json
import os
import re
import sys
from pathlib import Path
from typing import List, Optional

PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
              "uint32", "int64", "uint64", "string", "wstring"}
SEPARATOR = "=" * 80


def share_dirs() -> List[Path]:
    """Where installed interface packages keep msg/*.msg: the ament prefixes, else this Python's prefix."""
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    return [Path(p) / "share" for p in prefixes]


def msg_file(type_name: str, suffix: str = ".msg") -> Path:
    pkg, _, name = type_name.replace("/msg/", "/").partition("/")
    for share in share_dirs():
        path = share / pkg / "msg" / f"{name}{suffix}"
        if path.is_file():
            return path
    raise FileNotFoundError(f"no {suffix} definition for {type_name} under {[str(s) for s in share_dirs()]}")


def ros_type_name(type_name: str) -> str:
    """'sensor_msgs/JointState' or 'sensor_msgs/msg/JointState' -> 'sensor_msgs/msg/JointState' (rosbag2's)."""
    pkg, _, name = type_name.replace("/msg/", "/").partition("/")
    return f"{pkg}/msg/{name}"


def type_hash(type_name: str) -> Optional[str]:
    """The type's RIHS01 hash from the package's type description (.json beside the .msg), or None where the
    installed package ships none (pre-Iron packages)."""
    try:
        description = json.loads(msg_file(type_name, ".json").read_text())
    except (FileNotFoundError, ValueError):
        return None
    wanted = ros_type_name(type_name)
    return next((h["hash_string"] for h in description.get("type_hashes", []) if h.get("type_name") == wanted),
                None)


def _dependencies(pkg: str, text: str) -> List[str]:
    deps = []
    for line in text.splitlines():
        parts = line.split("#", 1)[0].split()
        if len(parts) < 2 or "=" in parts[1]:  # blank, or a constant definition
            continue
        base = re.sub(r"(<=\d+)?(\[.*\])?$", "", parts[0])  # drop bounds and array brackets
        if base in PRIMITIVES:
            continue
        if base == "Header":
            base = "std_msgs/Header"
        deps.append(base if "/" in base else f"{pkg}/{base}")
    return deps


def ros2msg_schema(type_name: str) -> str:
    """The full ros2msg definition of `pkg/msg/Name`, dependencies appended depth-first, each once."""
    pkg = type_name.split("/")[0]
    root = msg_file(type_name).read_text()
    parts, seen = [root.rstrip("\n")], set()
    stack = list(reversed(_dependencies(pkg, root)))
    while stack:
        dep = stack.pop()
        if dep in seen:
            continue
        seen.add(dep)
        text = msg_file(dep).read_text()
        parts.append(f"{SEPARATOR}\nMSG: {dep.replace('/msg/', '/')}\n{text.rstrip(chr(10))}")
        stack.extend(reversed(_dependencies(dep.split("/")[0], text)))
    return "\n".join(parts) + "\n"
