"""Every ctypes message of arm_control.messages against the Rust layout.

iceoryx2 checks only a payload's type name, size and alignment when a
service is opened; two fields swapped, or a field renamed, would pass that
and be misread. So the comparison here is field by field, with the layout
the Rust build itself reports (``armctl layouts --json``, from
``ipc_types::layout``, whose field lists the compiler holds complete).
"""

import ctypes
import json
import subprocess

import pytest

from arm_control import messages


@pytest.fixture(scope="module")
def rust(armctl):
    out = subprocess.run(
        [str(armctl), "layouts", "--json"], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0, f"armctl layouts --json failed: {out.stderr}"
    doc = json.loads(out.stdout)
    return doc


def _differences(r, cls):
    """What differs between the Rust layout ``r`` and the ctypes class, one
    line each."""
    where = f"{r['rust_name']} ({r['type_name']})"
    diffs = []
    if cls.type_name() != r["type_name"]:
        diffs.append(f"{where}: type name: Rust {r['type_name']!r}, Python {cls.type_name()!r}")
    if ctypes.sizeof(cls) != r["size"]:
        diffs.append(f"{where}: size: Rust {r['size']}, Python {ctypes.sizeof(cls)}")
    if ctypes.alignment(cls) != r["align"]:
        diffs.append(f"{where}: alignment: Rust {r['align']}, Python {ctypes.alignment(cls)}")
    py = [(name, getattr(cls, name)) for name, _ in cls._fields_]
    py_names = [n for n, _ in py]
    rust_names = [f["name"] for f in r["fields"]]
    for f in r["fields"]:
        if f["name"] not in py_names:
            diffs.append(
                f"{where}: field {f['name']!r} ({f['rust_type']}, offset {f['offset']}, "
                f"{f['size']} bytes) is in Rust, not in Python"
            )
            continue
        d = getattr(cls, f["name"])
        if (d.offset, d.size) != (f["offset"], f["size"]):
            diffs.append(
                f"{where}: field {f['name']!r}: Rust offset {f['offset']} size {f['size']} "
                f"({f['rust_type']}), Python offset {d.offset} size {d.size}"
            )
    for n in py_names:
        if n not in rust_names:
            diffs.append(f"{where}: field {n!r} is in Python, not in Rust")
    if not diffs and py_names != rust_names:
        diffs.append(f"{where}: field order: Rust {rust_names}, Python {py_names}")
    return diffs


def test_every_rust_message_has_a_python_class_with_its_exact_layout(rust):
    assert rust["layout_version"] == messages.LAYOUT_VERSION, (
        f"ipc-types layout v{rust['layout_version']}, arm_control.messages says "
        f"v{messages.LAYOUT_VERSION}"
    )
    by_name = {c.type_name(): c for c in messages.ALL}
    by_rust_name = {c.__name__: c for c in messages.ALL}
    diffs = []
    for r in rust["types"]:
        # found by type name, else by struct name (a bumped .vN is then a
        # named difference rather than a missing class)
        cls = by_name.get(r["type_name"]) or by_rust_name.get(r["rust_name"])
        if cls is None:
            diffs.append(f"{r['rust_name']} ({r['type_name']}): no class in arm_control.messages")
            continue
        diffs += _differences(r, cls)
    rust_names = {r["type_name"] for r in rust["types"]}
    rust_structs = {r["rust_name"] for r in rust["types"]}
    for c in messages.ALL:
        if c.type_name() not in rust_names and c.__name__ not in rust_structs:
            diffs.append(f"{c.__name__} ({c.type_name()}): a Python class of no Rust message")
    assert not diffs, "Python messages differ from the Rust layout:\n" + "\n".join(diffs)


def test_every_class_is_named_by_its_type_name_for_the_bindings(rust):
    # The iceoryx2 bindings name a payload by its type_name() when it has one
    # (iceoryx2.get_type_name); without it, by the class name, which no Rust
    # peer would match.
    import iceoryx2

    for c in messages.ALL:
        assert iceoryx2.get_type_name(c) == c.type_name()


def test_text_fields_and_law_names_read_back_and_refuse_bad_bytes():
    r = messages.ControlRequest.new(messages.RequestKind.SWAP, "nn-feedforward", "eta=0.1")
    assert (r.kind, r.law.parse(), r.get_text(), r.text_len) == (1, "nn-feedforward", "eta=0.1", 7)
    r.text[0] = 0xFF
    with pytest.raises(messages.TextError, match="offset 0"):
        r.get_text()
    r.text_len = messages.REQUEST_TEXT + 1
    with pytest.raises(messages.TextError, match="beyond"):
        r.get_text()
    with pytest.raises(messages.TextError, match="printable ASCII"):
        messages.LawName.of("pd é")
    with pytest.raises(messages.TextError, match="at most 32"):
        messages.LawName.of("x" * 33)
    n = messages.LawName.of("pd")
    n.bytes[5] = ord("x")
    with pytest.raises(messages.TextError, match="padding"):
        n.parse()
    assert str(n) == "<invalid>"
    x = messages.ExternalInput()
    messages.write_text(x, "params", "gain = 2.0\nname = \"é\"")
    assert x.params_len == len("gain = 2.0\nname = \"é\"".encode())
    assert messages.read_text(x, "params") == x.get_params() == "gain = 2.0\nname = \"é\""
    with pytest.raises(messages.TextError, match="holds 1024"):
        messages.write_text(x, "params", "x" * 1025)
    messages.write_text(x, "params", "é" * 1000, cut=True)
    assert x.params_len == 1024 and messages.read_text(x, "params") == "é" * 512
    assert messages.safe_state_name(0) == "running"
    assert messages.safe_state_name(5) == "tracking_error"
    assert messages.safe_state_name(99) == "unknown(99)"
    e = messages.ControlEvent()
    e.kind = messages.EventKind.SWAP_APPLIED
    assert e.kind_name() == "swap"
    e.kind = 99
    assert e.kind_name() == "unknown(99)"
