"""Every public field of the C++ config structs is settable from Python.

The fields are read from the headers themselves (data members of each
struct), so a field added in C++ and not bound fails here."""

import pathlib
import re

import pytest

import ironcal

ROOT = pathlib.Path(__file__).resolve().parents[2]
STRUCTS = {
    "MahonyConfig": ("core/include/ironcal/mahony.h", ironcal.MahonyConfig),
    "EkfConfig": ("core/include/ironcal/ekf.h", ironcal.EkfConfig),
    "ChangeDetectionConfig": ("core/include/ironcal/change_detector.h", ironcal.ChangeDetectionConfig),
    "CalibratorConfig": ("core/include/ironcal/calibrator.h", ironcal.CalibratorConfig),
    "SmootherSettings": ("smoother/include/ironcal/smoother/smoother.h", ironcal.SmootherSettings),
    "SmootherConfig": ("smoother/include/ironcal/smoother/smoother.h", ironcal.SmootherConfig),
}


def struct_fields(header: str, name: str) -> list:
    text = (ROOT / header).read_text()
    m = re.search(r"struct " + name + r"(?: : [\w:]+)? \{(.*?)\n\};", text, re.S)
    assert m, f"struct {name} not found in {header}"
    body = re.sub(r"//[^\n]*", "", m.group(1))
    fields = []
    for stmt in body.split(";"):
        stmt = " ".join(stmt.split())
        if not stmt or "(" in stmt.split("=")[0]:  # a method (or a constructor call in a default)
            continue
        decl = stmt.split("=")[0].split("{")[0].strip()
        while re.search(r"\([^()]*\)", stmt):  # initialisers: (a, b), f(x) ...
            stmt = re.sub(r"\([^()]*\)", "", stmt)
        # "double a = 1, b = 2" declares several: take each name.
        names = [p.split("=")[0].strip().split()[-1] for p in re.split(r",(?![^<]*>)", stmt)]
        if len(decl.split()) < 2:
            continue
        fields += [re.sub(r"\[.*", "", n) for n in names]
    return fields


@pytest.mark.parametrize("name", sorted(STRUCTS))
def test_every_config_field_is_settable_from_python(name):
    header, cls = STRUCTS[name]
    fields = struct_fields(header, name)
    assert len(fields) >= 2, fields  # the parser found the struct's fields
    obj = cls()
    missing = [f for f in fields if not hasattr(obj, f)]
    assert not missing, f"{name}: not bound in Python: {missing}"
    for f in fields:
        setattr(obj, f, getattr(obj, f))  # settable, and takes its own value back
