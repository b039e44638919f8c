"""Writes models/starleth/starleth.urdf from the numbers in models/starleth/README.md.

The URDF is committed; run this script after changing a number here, and update the README's table.
    python tools/make_starleth_urdf.py
"""

import pathlib

import numpy as np

# Main body (paper Sec. II: 13.2 kg; box size chosen, see README).
BODY_MASS = 13.2  # kg
BODY_SIZE = (0.50, 0.30, 0.15)  # m, length x width x height of the trunk box
# HAA joint positions in the body frame: x forward, y left (chosen, see README).
HIP_X = 0.25  # m
HIP_Y = 0.185  # m
# Leg (paper: 2.4 kg per leg, 200 mm segments; split chosen, actuators sit near the body).
HIP_MASS = 1.60  # kg, hip assembly (HAA output, HFE drive train, pulleys)
THIGH_MASS = 0.55  # kg
SHANK_MASS = 0.25  # kg, including the foot
THIGH_LENGTH = 0.20  # m
SHANK_LENGTH = 0.20  # m, knee axis to foot centre
FOOT_RADIUS = 0.015  # m
# Drive limits (see README: derived from the SEA drive numbers).
EFFORT_LIMIT = 19.0  # N m
VELOCITY_LIMIT = 12.0  # rad/s
HAA_LIMITS = (-0.70, 0.70)  # rad
HFE_LIMITS = (-2.00, 2.00)  # rad
KFE_LIMITS_FRONT = (-0.10, 2.60)  # rad, front knees bend backwards (X configuration)
KFE_LIMITS_HIND = (-2.60, 0.10)  # rad

LEGS = {  # name: (sign x, sign y)
    "LF": (1, 1),
    "RF": (1, -1),
    "LH": (-1, 1),
    "RH": (-1, -1),
}

COLORS = {
    "body": "0.15 0.35 0.75 1",
    "hip": "0.55 0.55 0.60 1",
    "thigh": "0.95 0.55 0.10 1",
    "shank": "0.20 0.20 0.20 1",
    "foot": "0.05 0.05 0.05 1",
}


def _box_inertia(m, a, b, c):
    return (m / 12 * (b * b + c * c), m / 12 * (a * a + c * c), m / 12 * (a * a + b * b))


def _rod_inertia(m, length, radius, axis="z"):
    """(ixx, iyy, izz) of a solid cylinder along the link frame's `axis`."""
    transverse, axial = m * (3 * radius**2 + length**2) / 12, m * radius**2 / 2
    return tuple(axial if name == axis else transverse for name in "xyz")


def _inertial(m, xyz, ixx_iyy_izz):
    ixx, iyy, izz = ixx_iyy_izz
    x, y, z = xyz
    return (
        f'    <inertial>\n      <origin xyz="{x:g} {y:g} {z:g}"/>\n      <mass value="{m:g}"/>\n'
        f'      <inertia ixx="{ixx:.6g}" ixy="0" ixz="0" iyy="{iyy:.6g}" iyz="0" izz="{izz:.6g}"/>\n'
        "    </inertial>\n"
    )


def _visual(name, geometry, xyz, color, rpy="0 0 0"):
    return (
        f'    <visual name="{name}">\n      <origin xyz="{xyz}" rpy="{rpy}"/>\n'
        f"      <geometry>{geometry}</geometry>\n"
        f'      <material name="{name}_color"><color rgba="{color}"/></material>\n'
        "    </visual>\n"
    )


def _leg(leg, sx, sy):
    kfe_limits = KFE_LIMITS_FRONT if sx > 0 else KFE_LIMITS_HIND
    out = []
    # Hip assembly: its mass sits close to the HAA axis, slightly outboard, in a cylinder along the HFE axis (y),
    # as drawn.
    out.append(f'  <link name="{leg}_HIP">\n')
    out.append(_inertial(HIP_MASS, (0, sy * 0.03, 0), _rod_inertia(HIP_MASS, 0.08, 0.04, axis="y")))
    out.append(
        _visual(
            f"{leg}_HIP",
            '<cylinder radius="0.045" length="0.08"/>',
            f"0 {sy * 0.03:g} 0",
            COLORS["hip"],
            rpy="1.5708 0 0",
        )
    )
    out.append("  </link>\n")
    out.append(f'  <link name="{leg}_THIGH">\n')
    out.append(_inertial(THIGH_MASS, (0, 0, -0.4 * THIGH_LENGTH), _rod_inertia(THIGH_MASS, THIGH_LENGTH, 0.02)))
    out.append(
        _visual(
            f"{leg}_THIGH",
            f'<box size="0.04 0.03 {THIGH_LENGTH:g}"/>',
            f"0 0 {-THIGH_LENGTH / 2:g}",
            COLORS["thigh"],
        )
    )
    out.append("  </link>\n")
    out.append(f'  <link name="{leg}_SHANK">\n')
    out.append(_inertial(SHANK_MASS, (0, 0, -0.5 * SHANK_LENGTH), _rod_inertia(SHANK_MASS, SHANK_LENGTH, 0.012)))
    out.append(
        _visual(
            f"{leg}_SHANK",
            f'<cylinder radius="0.012" length="{SHANK_LENGTH:g}"/>',
            f"0 0 {-SHANK_LENGTH / 2:g}",
            COLORS["shank"],
        )
    )
    out.append(
        _visual(
            f"{leg}_FOOT",
            f'<sphere radius="{FOOT_RADIUS:g}"/>',
            f"0 0 {-SHANK_LENGTH:g}",
            COLORS["foot"],
        )
    )
    # Point foot: the only collision geometry of the leg. Friction is replaced by the
    # scenario's terrain.friction when the station is built (Drake combines the two
    # surfaces' coefficients, so both must carry the same value).
    out.append(
        f'    <collision name="{leg}_FOOT">\n      <origin xyz="0 0 {-SHANK_LENGTH:g}"/>\n'
        f'      <geometry><sphere radius="{FOOT_RADIUS:g}"/></geometry>\n'
        "      <drake:proximity_properties>\n"
        '        <drake:mu_dynamic value="0.8"/>\n        <drake:mu_static value="0.8"/>\n'
        '        <drake:point_contact_stiffness value="2e5"/>\n'
        '        <drake:hunt_crossley_dissipation value="1.0"/>\n'
        '        <drake:relaxation_time value="0.005"/>\n'
        "      </drake:proximity_properties>\n    </collision>\n"
    )
    out.append("  </link>\n")
    joints = [
        ("HAA", "base", f"{leg}_HIP", f"{sx * HIP_X:g} {sy * HIP_Y:g} 0", "1 0 0", HAA_LIMITS),
        ("HFE", f"{leg}_HIP", f"{leg}_THIGH", "0 0 0", "0 1 0", HFE_LIMITS),
        ("KFE", f"{leg}_THIGH", f"{leg}_SHANK", f"0 0 {-THIGH_LENGTH:g}", "0 1 0", kfe_limits),
    ]
    for joint, parent, child, xyz, axis, (lo, hi) in joints:
        name = f"{leg}_{joint}"
        out.append(
            f'  <joint name="{name}" type="revolute">\n'
            f'    <parent link="{parent}"/>\n    <child link="{child}"/>\n'
            f'    <origin xyz="{xyz}"/>\n    <axis xyz="{axis}"/>\n'
            f'    <limit lower="{lo:g}" upper="{hi:g}" effort="{EFFORT_LIMIT:g}"'
            f' velocity="{VELOCITY_LIMIT:g}"/>\n'
            "  </joint>\n"
            f'  <transmission name="{name}_transmission">\n'
            "    <type>transmission_interface/SimpleTransmission</type>\n"
            f'    <joint name="{name}"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>\n'
            f'    <actuator name="{name}"><mechanicalReduction>1</mechanicalReduction></actuator>\n'
            "  </transmission>\n"
        )
    return "".join(out)


def make_urdf() -> str:
    sx, sy, sz = BODY_SIZE
    parts = [
        '<?xml version="1.0"?>\n',
        "<!-- StarlETH (Hutter et al. 2012). Generated by tools/make_starleth_urdf.py;"
        " numbers and their sources: README.md. -->\n",
        '<robot name="starleth" xmlns:drake="http://drake.mit.edu">\n',
        '  <link name="base">\n',
        _inertial(BODY_MASS, (0, 0, 0), _box_inertia(BODY_MASS, sx, sy, sz)),
        _visual("base", f'<box size="{sx:g} {sy:g} {sz:g}"/>', "0 0 0", COLORS["body"]),
        '    <collision name="base">\n      <geometry>'
        f'<box size="{sx:g} {sy:g} {sz:g}"/></geometry>\n    </collision>\n',
        "  </link>\n",
    ]
    for leg, (lx, ly) in LEGS.items():
        parts.append(_leg(leg, lx, ly))
    parts.append("</robot>\n")
    return "".join(parts)


def main():
    path = pathlib.Path(__file__).resolve().parents[1] / "models" / "starleth" / "starleth.urdf"
    path.write_text(make_urdf())
    total = BODY_MASS + 4 * (HIP_MASS + THIGH_MASS + SHANK_MASS)
    print(f"wrote {path} (total mass {total:.2f} kg, {np.round(total)} kg to the paper's precision)")


if __name__ == "__main__":
    main()
