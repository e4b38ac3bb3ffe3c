"""Must-show 7: a robot or motor description with a missing field, a negative mass or
resistance, or inconsistent array sizes is rejected with an error naming the field."""

import copy
import tomllib

import pytest

from description.robot import ROBOTS_DIR, RobotConfigError, load_robot, robot_from_table


def _table(name="rvm1"):
    with open(ROBOTS_DIR / f"{name}.toml", "rb") as f:
        return tomllib.load(f)


def _without(table, *path):
    table = copy.deepcopy(table)
    node = table
    for key in path[:-1]:
        node = node[key]
    del node[path[-1]]
    return table


@pytest.mark.parametrize("path, message", [
    (("joints", "J2", "gear_ratio"), r"^joints\[1\]\.gear_ratio is missing$"),
    (("joints", "J4", "encoder_counts_per_rev"), r"^joints\[3\]\.encoder_counts_per_rev is missing$"),
    (("joints", "J1", "link", "mass_kg"), r"^joints\[0\]\.link\.mass_kg is missing$"),
    (("motors", "re30", "armature_inductance_mH"),
     r"^motors\.re30\.armature_inductance_mH is missing$"),
    (("motors", "re25", "rotor_inertia_gcm2"), r"^motors\.re25\.rotor_inertia_gcm2 is missing$"),
    (("geometry", "forearm"), r"^geometry\.forearm is missing$"),
    (("payload",), r"^payload is missing$"),
])
def test_missing_field_is_named(path, message):
    with pytest.raises(RobotConfigError, match=message):
        robot_from_table(_without(_table(), *path))


@pytest.mark.parametrize("override, message", [
    ({"joints": {"J3": {"gear_ratio": -3}}}, r"^joints\[2\]\.gear_ratio must be > 0, got -3$"),
    ({"joints": {"J3": {"link": {"mass_kg": -1.5}}}},
     r"^joints\[2\]\.link\.mass_kg must be >= 0, got -1\.5$"),
    ({"payload": {"mass_kg": -1.2}}, r"^payload\.mass_kg must be >= 0, got -1\.2$"),
    ({"motors": {"re30": {"armature_resistance_ohm": -0.611}}},
     r"^motors\.re30\.armature_resistance_ohm must be > 0, got -0\.611$"),
    ({"motors": {"re25": {"torque_constant_mNm_per_A": 0}}},
     r"^motors\.re25\.torque_constant_mNm_per_A must be > 0, got 0$"),
    ({"joints": {"J1": {"coulomb_friction": -0.1}}},
     r"^joints\[0\]\.coulomb_friction must be >= 0, got -0\.1$"),
    ({"joints": {"J5": {"link": {"inertia_kgm2": [1e-4, 1e-4, -1e-4, 0, 0, 0]}}}},
     r"^joints\[4\]\.link\.inertia_kgm2 must be positive semi-definite"),
])
def test_negative_value_is_named(override, message):
    with pytest.raises(RobotConfigError, match=message):
        load_robot("rvm1", overrides=override)


@pytest.mark.parametrize("override, message", [
    ({"joints": {"J1": {"viscous_friction": {"coefficients": [0.3, 0.2, 0.1]}}}},
     r"^joints\[0\]\.viscous_friction\.coefficients must have as many elements as "
     r"joints\[0\]\.viscous_friction\.speeds \(4\), got 3$"),
    ({"joints": {"J2": {"link": {"com_mm": [110.0, 0.0]}}}},
     r"^joints\[1\]\.link\.com_mm must have 3 elements, got 2$"),
    ({"joints": {"J2": {"link": {"inertia_kgm2": [1.0, 1.0, 1.0]}}}},
     r"^joints\[1\]\.link\.inertia_kgm2 must have 6 elements, got 3$"),
    ({"joints": {"J6": {"type": "revolute"}}},
     r"^joints must have 5 entries for kinematics 'rvm1', got 6$"),
])
def test_inconsistent_sizes_are_named(override, message):
    with pytest.raises(RobotConfigError, match=message):
        load_robot("rvm1", overrides=override)


@pytest.mark.parametrize("override, message", [
    ({"joints": {"J1": {"min_deg": 10.0, "max_deg": -10.0}}},
     r"^joints\[0\]\.min_deg must be < joints\[0\]\.max_deg"),
    ({"joints": {"J2": {"home_deg": 120.0}}},
     r"^joints\[1\]\.home_deg must lie in \[-30\.0, 100\.0\], got 120\.0$"),
    ({"joints": {"J4": {"encoder_counts_per_rev": 381}}},
     r"^joints\[3\]\.encoder_counts_per_rev must be a positive multiple of 4"),
    ({"joints": {"J4": {"motor": "re99"}}}, r"^joints\[3\]\.motor names no entry of \[motors\]"),
    ({"joints": {"J3": {"type": "prismatic"}}},
     r"^joints\[2\]\.type must be 'revolute' for this robot's kinematics"),
    ({"joints": {"J1": {"viscous_friction": {"speeds": [0.0, 1.0, 0.5, 2.0]}}}},
     r"^joints\[0\]\.viscous_friction\.speeds must be >= 0 and strictly increasing"),
    ({"total_mass_kg": 25.0}, r"^total_mass_kg must equal base_mass_kg plus the link masses"),
    ({"kinematics": "delta"}, r"^kinematics must be one of rvm1, scara, got 'delta'$"),
    ({"joints": {"J1": {"gear_ratio": "100"}}},
     r"^joints\[0\]\.gear_ratio must be a finite number, got '100'$"),
])
def test_out_of_range_values_are_named(override, message):
    with pytest.raises(RobotConfigError, match=message):
        load_robot("rvm1", overrides=override)


def test_prismatic_joint_needs_a_screw_lead():
    with pytest.raises(RobotConfigError, match=r"^joints\[2\]\.screw_lead_mm is missing$"):
        robot_from_table(_without(_table("scara"), "joints", "J3", "screw_lead_mm"))


def test_unknown_robot_and_bad_files_are_named(tmp_path):
    with pytest.raises(RobotConfigError, match=r"robot 'puma' is not a built-in robot "
                                               r"\(rvm1, scara\)"):
        load_robot("puma")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \n")
    with pytest.raises(RobotConfigError, match=r"bad\.toml' is not valid TOML"):
        load_robot(bad)
    with pytest.raises(RobotConfigError, match=r"cannot read robot file"):
        load_robot(tmp_path / "absent.toml")
