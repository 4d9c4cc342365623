"""Planar washer models written as MJCF from one description, for the reference tests.

The same description gives the XML that twin loads and the reference_ode.Group that the
independent solver integrates, so a test can hold any layout (asymmetric, friction dampers, a
rolling tub with a side motor) against the reference.
"""

from __future__ import annotations

import dataclasses
import math

from reference_ode import Element, Group, Mass


def sidemotor_group(d, machine) -> Group:
    """models/washer2d_sidemotor.xml transcribed by hand for the reference: its masses and offsets,
    sites, springs and their rest lengths, for a design d of its variables and a Machine."""
    tub = machine.group_mass_kg - 5 - 6 - d["cw"] - machine.unbalance_mass_kg
    masses = (Mass(tub, 0, 0, 1.3), Mass(5, 0, 0, 0), Mass(6, 0.22, -0.18, 0.01), Mass(d["cw"], -0.2, 0.2, 0.005))
    els = (Element((0.1, 0.26), (0.075, 0.19), k=d["k_r"], rest=0.151),
           Element((-0.19, 0.25), (-d["x_l"], 0.11), k=d["k_l"], rest=0.1215),
           Element((0.16, -0.255), (0.0, -d["zd"]), c=30, friction=d["fric"]),
           Element((-0.16, -0.255), (0.0, -d["zd"]), c=30, friction=d["fric"]))
    return Group(masses, els, machine.unbalance_mass_kg, machine.unbalance_radius_m, machine.unbalance_angle_rad,
                 drum_iyy=0.3, roll=True, gravity=True)


@dataclasses.dataclass(frozen=True)
class Part:
    name: str
    m: float
    x: float = 0.0
    z: float = 0.0
    iyy: float = 1e-3


@dataclasses.dataclass(frozen=True)
class Link:
    name: str
    site: tuple[float, float]
    vector: tuple[float, float]
    k: float = 0.0
    c: float = 0.0
    friction: float = 0.0
    rest: float | None = None


@dataclasses.dataclass(frozen=True)
class Layout:
    tub_m: float
    links: tuple[Link, ...]
    parts: tuple[Part, ...] = ()
    tub_iyy: float = 1.0
    drum_m: float = 5.0
    drum_iyy: float = 0.3
    mu: float = 0.712
    r: float = 0.25
    beta0: float = 0.0
    roll: bool = False
    gravity: bool = False
    option: str = 'timestep="0.005" integrator="RK4"'
    friction_solref: str = "0.002 1"
    custom: str = ""  # extra <custom> lines (variables)
    rest_mode: str = "xml"

    @property
    def group_mass(self) -> float:
        return self.tub_m + self.drum_m + self.mu + sum(p.m for p in self.parts)

    def group(self) -> Group:
        masses = [Mass(self.tub_m, 0.0, 0.0, self.tub_iyy), Mass(self.drum_m, 0.0, 0.0, 0.0)]
        masses += [Mass(p.m, p.x, p.z, p.iyy) for p in self.parts]
        els = tuple(Element(lk.site, lk.vector, lk.k, lk.c, lk.friction, lk.rest) for lk in self.links)
        return Group(tuple(masses), els, self.mu, self.r, self.beta0, drum_iyy=self.drum_iyy,
                     roll=self.roll, gravity=self.gravity)

    def xml(self) -> str:
        z0 = 0.5
        g = "0 0 -9.81" if self.gravity else "0 0 0"
        sites_cab, sites_tub, tendons = [], [], []
        for lk in self.links:
            ax, az = lk.site[0] + lk.vector[0], z0 + lk.site[1] + lk.vector[1]
            sites_cab.append(f'<site name="{lk.name}_anchor" pos="{ax!r} 0 {az!r}"/>')
            sites_tub.append(f'<site name="{lk.name}_tub" pos="{lk.site[0]!r} 0 {lk.site[1]!r}"/>')
            attrs = f'stiffness="{lk.k!r}" damping="{lk.c!r}"'
            if lk.friction:
                attrs += f' frictionloss="{lk.friction!r}" solreffriction="{self.friction_solref}"'
            if lk.rest is not None:
                attrs += f' springlength="{lk.rest!r}"'
            tendons.append(f'<spatial name="{lk.name}" {attrs}><site site="{lk.name}_anchor"/>'
                           f'<site site="{lk.name}_tub"/></spatial>')
        parts = "".join(f'<body name="{p.name}" pos="{p.x!r} 0 {p.z!r}"><inertial pos="0 0 0" mass="{p.m!r}" '
                        f'diaginertia="{p.iyy!r} {p.iyy!r} {p.iyy!r}"/></body>' for p in self.parts)
        roll = '<joint name="tub_roll" type="hinge" axis="0 -1 0"/>' if self.roll else ""
        ub = (self.r * math.cos(self.beta0), self.r * math.sin(self.beta0))
        rest = f'<text name="twin:rest_length" data="{self.rest_mode}"/>'
        return f"""<mujoco model="planar_test">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option {self.option} gravity="{g}"/>
  <custom><numeric name="machine_mass_kg" data="{self.group_mass + 30!r}"/>{rest}{self.custom}</custom>
  <worldbody>
    <body name="cabinet"><inertial pos="0 0 0.5" mass="30" diaginertia="3 3 2"/>{''.join(sites_cab)}</body>
    <body name="tub" pos="0 0 {z0}">
      <joint name="tub_x" type="slide" axis="1 0 0"/><joint name="tub_z" type="slide" axis="0 0 1"/>{roll}
      <inertial pos="0 0 0" mass="{self.tub_m!r}" diaginertia="{self.tub_iyy!r} {self.tub_iyy!r} {self.tub_iyy!r}"/>
      {''.join(sites_tub)}{parts}
      <body name="drum"><joint name="drum_spin" type="hinge" axis="0 -1 0"/>
        <inertial pos="0 0 0" mass="{self.drum_m!r}" diaginertia="0.16 {self.drum_iyy!r} 0.16"/>
        <body name="unbalance" pos="{ub[0]!r} 0 {ub[1]!r}"><inertial pos="0 0 0" mass="{self.mu!r}" diaginertia="1e-9 1e-9 1e-9"/></body>
      </body>
    </body>
  </worldbody>
  <tendon>{''.join(tendons)}</tendon>
  <actuator><velocity name="spin" joint="drum_spin" kv="100"/></actuator>
</mujoco>"""
