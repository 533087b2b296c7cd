#!/usr/bin/env python3
"""Copies the shipped arms out of PyPI example-robot-data 6.0.0 into robots/,
keeping only what the dynamics read: links with their <inertial>, joints with
origin, axis, limit and dynamics. Visuals, collisions, materials,
transmissions, gazebo and ros2_control blocks are dropped. The Panda's two
finger joints (prismatic, one a mimic) are made fixed at q = 0, so the file
is a serial chain; Pinocchio is compared on the same stripped file.

Run with a Python that has example-robot-data==6.0.0 installed:
    python3 -m venv V && V/bin/pip install example-robot-data==6.0.0
    V/bin/python tests/oracle/strip_urdf.py
It rewrites robots/{panda,ur5,xarm7}.urdf and robots/licenses/*.
"""
import pathlib
import shutil
import sys
import xml.etree.ElementTree as ET

ROOT = pathlib.Path(__file__).resolve().parents[2]
OUT = ROOT / "robots"

# name -> (path in the package, joints to make fixed, licence file or README)
ARMS = {
    "panda": ("panda_description/urdf/panda.urdf",
              ["panda_finger_joint1", "panda_finger_joint2"], "panda_description/LICENSE"),
    "ur5": ("ur_description/urdf/ur5_robot.urdf", [], "ur_description/README.md"),
    "xarm7": ("xarm_description/urdf/xarm7.urdf", [], "xarm_description/README.md"),
}
KEEP_JOINT = {"origin", "parent", "child", "axis", "limit", "dynamics", "mimic"}


def package_dir():
    for p in sys.path:
        d = pathlib.Path(p) / "cmeel.prefix" / "share" / "example-robot-data"
        if d.is_dir():
            return d
    sys.exit("strip_urdf.py: example-robot-data is not installed in this Python "
             "(pip install example-robot-data==6.0.0)")


def strip(src, to_fix):
    tree = ET.parse(src)
    robot = tree.getroot()
    for child in list(robot):
        if child.tag == "link":
            for sub in list(child):
                if sub.tag != "inertial":
                    child.remove(sub)
        elif child.tag == "joint":
            if child.get("name") in to_fix:
                child.set("type", "fixed")
                for sub in list(child):
                    if sub.tag in ("axis", "limit", "dynamics", "mimic", "safety_controller"):
                        child.remove(sub)
            for sub in list(child):
                if sub.tag not in KEEP_JOINT:
                    child.remove(sub)
        else:
            robot.remove(child)
    ET.indent(tree, space="  ")
    return ET.tostring(robot, encoding="unicode")


def main():
    pkg = package_dir()
    version = "6.0.0"
    meta = list(pathlib.Path(pkg).parents[2].glob("example_robot_data-*.dist-info"))
    if meta:
        version = meta[0].name.removeprefix("example_robot_data-").removesuffix(".dist-info")
    (OUT / "licenses").mkdir(parents=True, exist_ok=True)
    for name, (rel, to_fix, lic) in ARMS.items():
        body = strip(pkg / "robots" / rel, to_fix)
        fixed = f"; joints made fixed: {', '.join(to_fix)}" if to_fix else ""
        head = (f'<?xml version="1.0"?>\n<!-- From PyPI example-robot-data {version} '
                f"(BSD), robots/{rel}, stripped by tests/oracle/strip_urdf.py "
                f"(visuals, collisions, materials, transmissions removed{fixed}). "
                f"Licence: robots/licenses/. -->\n")
        (OUT / f"{name}.urdf").write_text(head + body + "\n")
        shutil.copy(pkg / "robots" / lic, OUT / "licenses" / f"{name}-{pathlib.Path(lic).name}")
        print(f"wrote robots/{name}.urdf")
    top = list(pathlib.Path(pkg).parents[2].glob("example_robot_data-*.dist-info/licenses/LICENSE"))
    if top:
        shutil.copy(top[0], OUT / "licenses" / "example-robot-data-LICENSE")


if __name__ == "__main__":
    main()
