"""The MJCF contract: every required part is checked by name, renames can be declared in <custom>."""

import re

import pytest

from twin import evaluate, load_model
from twin.core.errors import ModelError
from twin.model.twin_model import TwinModel, default_model_path

SHIPPED = default_model_path().read_text()
# The shipped model without its variable declarations: a model written for the paper's implied six.
XML = "\n".join(line for line in SHIPPED.splitlines()
                if not any(k in line for k in ("twin:var", "twin:rest_length", "declared by what", "The drawn pose",
                                               "on they carry")))


def rename(xml: str, old: str, new: str) -> str:
    """Rename an element and every reference to it (names are quoted exactly)."""
    out = xml.replace(f'"{old}"', f'"{new}"')
    assert out != xml
    return out


def declare(xml: str, *lines: str) -> str:
    return xml.replace("<custom>", "<custom>\n    " + "\n    ".join(lines), 1)


@pytest.mark.parametrize("old, new, text", [
    ("tub", "basket", "missing body 'tub' (tub; found: basket, cabinet, drum, unbalance)"),
    ("drum_spin", "spinner", "missing joint 'drum_spin' (drum joint; found: spinner, tub_x, tub_z)"),
    ("spin", "motor", "missing actuator 'spin' (spin actuator; found: motor)"),
    ("unbalance", "load", "missing body 'unbalance' (unbalance; found: cabinet, drum, load, tub)"),
    ("cabinet", "housing", "missing body 'cabinet' (cabinet; found: drum, housing, tub, unbalance)"),
    ("spring1", "coil1", "missing spring tendon(s) spring1 (found: coil1, damper1, damper2, spring2)"),
    ("damper2", "shock2", "missing damper tendon(s) damper2 (found: damper1, shock2, spring1, spring2)"),
])
def test_each_missing_part_is_named_with_what_was_found(old, new, text):
    with pytest.raises(ModelError) as e:
        TwinModel(rename(XML, old, new), where="user.xml")
    assert text in str(e.value) and "user.xml" in str(e.value) and "\n" not in str(e.value)


def test_renamed_parts_are_accepted_when_declared():
    xml = XML
    for old, new in (("tub", "basket"), ("drum_spin", "spinner"), ("spin", "motor"), ("unbalance", "load"),
                     ("cabinet", "housing"), ("spring1", "coil1"), ("spring2", "coil2"), ("damper1", "shock1"),
                     ("damper2", "shock2")):
        xml = rename(xml, old, new)
    xml = declare(xml, '<text name="twin:tub" data="basket"/>', '<text name="twin:drum_joint" data="spinner"/>',
                  '<text name="twin:spin_actuator" data="motor"/>', '<text name="twin:unbalance" data="load"/>',
                  '<text name="twin:cabinet" data="housing"/>', '<text name="twin:springs" data="coil1 coil2"/>',
                  '<text name="twin:dampers" data="shock1 shock2"/>')
    renamed = TwinModel(xml, where="renamed.xml")
    original = TwinModel(XML, where="legacy.xml")
    assert renamed.design == original.design == load_model().design and renamed.machine == original.machine
    a = evaluate(original, [original.design])[0]
    b = evaluate(renamed, [renamed.design])[0]
    assert a == b  # same physics, bit for bit


def test_sensors_twin_reads_are_added_when_the_model_has_none():
    bare = re.sub(r"<sensor>.*</sensor>", "", XML, flags=re.S)
    twin = TwinModel(bare, where="bare.xml")
    m = evaluate(twin, [twin.design])[0]
    ref = evaluate(TwinModel(XML, where="legacy.xml"), [twin.design])[0]
    assert m.x_ss_amp_mm == pytest.approx(ref.x_ss_amp_mm, rel=1e-12)


def test_every_problem_is_reported_at_once():
    xml = declare(rename(rename(XML, "tub", "basket"), "spin", "motor"),
                  '<text name="twin:springs" data="spring1 spring9"/>',
                  '<numeric name="twin:bounds:k" data="7000 5000"/>',
                  '<text name="twin:variables" data="k c wobble"/>')
    with pytest.raises(ModelError) as e:
        TwinModel(xml, where="many.xml")
    msg = str(e.value)
    for part in ("missing body 'tub'", "missing actuator 'spin'", "missing spring tendon(s) spring9",
                 "'twin:bounds:k': bounds must be two numbers low < high", "declared variable 'wobble'"):
        assert part in msg


def test_declared_levels_and_bounds_make_the_model_space():
    xml = declare(XML, '<text name="twin:variables" data="k c zd"/>',
                  '<numeric name="twin:levels:k" data="5000 6000 7000"/>',
                  '<numeric name="twin:bounds:c" data="100 500"/>')
    space = TwinModel(xml, where="declared.xml").space()
    assert space.names == ("k", "c", "zd")
    assert space.genes[0].levels == (5000, 6000, 7000) and space.genes[1].levels is None
    assert (space.genes[1].low, space.genes[1].high) == (100, 500)
    assert len(space.genes[2].levels) == 8  # undeclared range: the paper's levels


def test_a_declaration_for_an_undeclared_variable_is_refused():
    xml = declare(XML, '<text name="twin:variables" data="k c"/>', '<numeric name="twin:levels:zd" data="0.1 0.2"/>')
    with pytest.raises(ModelError, match="declares levels for 'zd', which is not a declared variable"):
        TwinModel(xml, where="x.xml")


def test_tendon_must_join_tub_and_cabinet():
    xml = XML.replace('<site site="spring1_cabinet"/>', '<site site="spring2_tub"/>', 1)
    with pytest.raises(ModelError, match="spring 'spring1' needs one site on the tub and one off it"):
        TwinModel(xml, where="x.xml")
