"""The planar multibody biped: parameters from YAML, MJCF generation, compiled model.

Bodies (all hinges about +y, so a positive angle pitches forward, nose down, the
sign of φ in the three-mass model):

    trunk  (floating base: slide x, slide z, hinge pitch at the trunk CoM)
      thigh_i  (hip_i)       i = 0, 1 at y = ±hip_lateral_offset
        shank_i  (knee_i)
          foot_i  (ankle_i)  ankle over the sole centre
            sole_i  (spring_i: vertical slide with the contact spring-damper)
                             the box sole, the only geoms that collide

The three root joints restrict the floating base to the sagittal plane; the two
legs sit in parallel planes y = ±offset only so that each foot can have its own
row of ground plates (one "lane" per foot, as in the paper, so a raised plate
never hits the other foot from the side). Only the feet collide, each with its
own lane only (contype/conaffinity bits). Plates are mocap bodies, so a run sets
their heights in MjData without recompiling.

Inertias are given explicitly (``<inertial>``); geoms carry no mass. Only the
pitch inertia Iyy matters for planar motion; Ixx, Izz are set to valid values.
"""

from __future__ import annotations

import dataclasses
import math
import os
from typing import Any, Mapping

import numpy as np

from ground_height_corrector.model.params import (ConfigError, GRAVITY, load_yaml_file,
                                                  merge_layers, Spec)

_HERE = os.path.dirname(os.path.abspath(__file__))

# Joint order of the actuated joints (actuator k; their qpos addresses are in
# CompiledBiped.joint_qpos); actuators 6 and 7 are the ankle torque motors of foot 0
# and foot 1. The root joints are qpos 0, 1, 2.
JOINTS = ('hip0', 'knee0', 'ankle0', 'hip1', 'knee1', 'ankle1')
ANKLE_MOTORS = (6, 7)
ROOT_X, ROOT_Z, ROOT_PITCH = 0, 1, 2

SCHEMA: dict[str, dict[str, Spec]] = {
    'trunk': {
        'mass': Spec(float, 0.0, 1000.0, 'kg', 'trunk mass (above the hips)', low_open=True),
        'pitch_inertia': Spec(float, 0.0, 500.0, 'kg m^2', 'trunk pitch inertia', low_open=True),
        'com_above_hip': Spec(float, -1.0, 2.0, 'm', 'trunk CoM above the hip axis'),
        'hip_lateral_offset': Spec(float, 0.0, 1.0, 'm', 'hip / lane y offset', low_open=True),
    },
    'thigh': {
        'mass': Spec(float, 0.0, 100.0, 'kg', 'thigh mass', low_open=True),
        'length': Spec(float, 0.0, 2.0, 'm', 'hip to knee', low_open=True),
        'com_from_joint': Spec(float, 0.0, 2.0, 'm', 'CoM below the hip'),
        'pitch_inertia': Spec(float, 0.0, 10.0, 'kg m^2', 'about the CoM', low_open=True),
    },
    'shank': {
        'mass': Spec(float, 0.0, 100.0, 'kg', 'shank mass', low_open=True),
        'length': Spec(float, 0.0, 2.0, 'm', 'knee to ankle', low_open=True),
        'com_from_joint': Spec(float, 0.0, 2.0, 'm', 'CoM below the knee'),
        'pitch_inertia': Spec(float, 0.0, 10.0, 'kg m^2', 'about the CoM', low_open=True),
    },
    'foot': {
        'mass': Spec(float, 0.0, 100.0, 'kg', 'foot mass incl. the sole', low_open=True),
        'sole_mass': Spec(float, 0.0, 100.0, 'kg', 'mass of the sprung sole plate',
                          low_open=True),
        'length': Spec(float, 0.0, 1.0, 'm', 'sole length', low_open=True),
        'width': Spec(float, 0.0, 1.0, 'm', 'sole width', low_open=True),
        'height': Spec(float, 0.0, 0.5, 'm', 'foot box height', low_open=True),
        'ankle_height': Spec(float, 0.0, 0.5, 'm', 'ankle axis above the sole', low_open=True),
        'pitch_inertia': Spec(float, 0.0, 10.0, 'kg m^2', 'about the CoM', low_open=True),
    },
    'contact': {
        'friction': Spec(float, 0.0, 10.0, '-', 'Coulomb friction', low_open=True),
        'sole_stiffness': Spec(float, 0.0, 1e9, 'N/m', 'sole spring per foot', low_open=True),
        'sole_damping': Spec(float, 0.0, 1e7, 'N s/m', 'sole damper per foot'),
        'timeconst': Spec(float, 0.0, 1.0, 's', 'solref time constant', low_open=True),
        'dampratio': Spec(float, 0.0, 10.0, '-', 'solref damping ratio', low_open=True),
        'impedance_min': Spec(float, 0.0001, 0.9999, '-', 'solimp d0'),
        'impedance_max': Spec(float, 0.0001, 0.9999, '-', 'solimp dwidth'),
        'impedance_width': Spec(float, 0.0, 1.0, 'm', 'solimp width', low_open=True),
    },
    'servo': {
        'hip_kp': Spec(float, 0.0, 1e7, 'N m/rad', 'hip servo stiffness', low_open=True),
        'hip_kd': Spec(float, 0.0, 1e5, 'N m s/rad', 'hip servo damping'),
        'knee_kp': Spec(float, 0.0, 1e7, 'N m/rad', 'knee servo stiffness', low_open=True),
        'knee_kd': Spec(float, 0.0, 1e5, 'N m s/rad', 'knee servo damping'),
        'ankle_kp': Spec(float, 0.0, 1e7, 'N m/rad', 'swing ankle stiffness', low_open=True),
        'ankle_kd': Spec(float, 0.0, 1e5, 'N m s/rad', 'swing ankle damping'),
        'hip_armature': Spec(float, 0.0, 100.0, 'kg m^2', 'reflected drive inertia, hip'),
        'knee_armature': Spec(float, 0.0, 100.0, 'kg m^2', 'reflected drive inertia, knee'),
        'ankle_armature': Spec(float, 0.0, 100.0, 'kg m^2', 'reflected drive inertia, ankle'),
    },
    'stance': {
        'load_threshold': Spec(float, 0.0, 1e6, 'N', 'load for full torque-mode ankle',
                               low_open=True),
        'cop_limit': Spec(float, 0.0, 1.0, '-', 'CoP shift limit / half sole', low_open=True),
        'force_filter': Spec(float, 0.0, 0.1, 's', 'foot-load filter time constant'),
        'flat_kp': Spec(float, 0.0, 1e6, 'N m/rad', 'foot-flat feedback, stiffness'),
        'flat_kd': Spec(float, 0.0, 1e4, 'N m s/rad', 'foot-flat feedback, damping'),
    },
    'ground': {
        'plate_thickness': Spec(float, 0.0, 10.0, 'm', 'plate box height', low_open=True),
        'plate_width': Spec(float, 0.0, 2.0, 'm', 'plate box lateral width', low_open=True),
    },
    'simulation': {
        'control_substeps': Spec(int, 1, 50, '-', 'control updates per reduced-model sample'),
        'physics_substeps': Spec(int, 1, 50, '-', 'MuJoCo steps per control update'),
        'warmup_steps': Spec(int, 0, 50, '-', 'flat steps walked before t = 0 (even)'),
        'max_reach': Spec(float, 0.5, 0.9999, '-', 'largest hip-ankle distance / leg length'),
    },
}


def _frozen(group: str):
    fields = [(name, Any) for name in SCHEMA[group]]
    return dataclasses.make_dataclass('Multibody' + group.capitalize() + 'Params', fields,
                                      frozen=True)


_GROUP_TYPES = {group: _frozen(group) for group in SCHEMA}


@dataclasses.dataclass(frozen=True)
class MultibodyConfig:
    """Every multibody parameter, validated against the three-mass Config, immutable."""

    trunk: Any
    thigh: Any
    shank: Any
    foot: Any
    contact: Any
    servo: Any
    stance: Any
    ground: Any
    simulation: Any

    @property
    def leg_mass(self) -> float:
        """Thigh + shank + foot [kg]."""
        return self.thigh.mass + self.shank.mass + self.foot.mass

    @property
    def total_mass(self) -> float:
        """Trunk + two legs [kg]."""
        return self.trunk.mass + 2.0 * self.leg_mass

    @property
    def leg_length(self) -> float:
        """Thigh + shank, hip axis to ankle axis when straight [m]."""
        return self.thigh.length + self.shank.length

    def as_dict(self) -> dict[str, dict[str, Any]]:
        """Nested plain dict, the shape of the YAML's ``multibody`` mapping."""
        return {g: dataclasses.asdict(getattr(self, g)) for g in SCHEMA}

    def replace(self, config, **groups: Mapping[str, Any]) -> 'MultibodyConfig':
        """Return a copy with some fields changed, re-validated against ``config``."""
        flat = self.as_dict()
        for group, values in groups.items():
            if group not in SCHEMA:
                raise ConfigError(f'unknown multibody parameter group {group!r}')
            flat[group] = {**flat[group], **dict(values)}
        return from_dict(flat, config)


def default_multibody_path() -> str:
    """Path of the packaged config/multibody.yaml (source tree or installed share)."""
    import sys
    candidates = [os.path.join(_HERE, '..', '..', 'config', 'multibody.yaml'),
                  os.path.join(sys.prefix, 'share', 'ground_height_corrector', 'config',
                               'multibody.yaml')]
    try:
        from ament_index_python.packages import get_package_share_directory
        candidates.append(os.path.join(get_package_share_directory('ground_height_corrector'),
                                       'config', 'multibody.yaml'))
    except Exception:  # noqa: BLE001 - no ament index, or the package is not installed there
        pass
    for path in candidates:
        if os.path.isfile(path):
            return os.path.normpath(path)
    raise ConfigError('packaged config/multibody.yaml not found')


def _read(path: str) -> dict:
    doc = load_yaml_file(path, 'multibody file')
    if not isinstance(doc, dict) or not isinstance(doc.get('multibody'), dict):
        raise ConfigError(f'{path}: no top-level "multibody:" mapping')
    return doc['multibody']


def from_dict(values: Mapping[str, Mapping[str, Any]], config) -> MultibodyConfig:
    """Validate a complete nested mapping into a MultibodyConfig (checked against ``config``)."""
    unknown = set(values) - set(SCHEMA)
    if unknown:
        raise ConfigError(f'unknown multibody parameter group(s): {sorted(unknown)}')
    groups = {}
    for group, specs in SCHEMA.items():
        given = values.get(group, {})
        if not isinstance(given, Mapping):
            raise ConfigError(f'multibody group {group!r} must be a mapping')
        extra = set(given) - set(specs)
        missing = set(specs) - set(given)
        if extra:
            raise ConfigError(f'unknown parameter(s) in multibody.{group}: {sorted(extra)}')
        if missing:
            raise ConfigError(f'missing parameter(s) in multibody.{group}: {sorted(missing)}')
        checked = {n: s.check(f'multibody.{group}.{n}', given[n]) for n, s in specs.items()}
        groups[group] = _GROUP_TYPES[group](**checked)
    mb = MultibodyConfig(**groups)
    _check_consistency(mb, config)
    return mb


def _close(a: float, b: float) -> bool:
    return abs(a - b) <= 1e-9 * max(1.0, abs(a), abs(b))


def _check_consistency(mb: MultibodyConfig, config) -> None:
    """Check that the multibody robot is the three-mass robot with its mass distributed."""
    robot = config.robot
    checks = (
        ('trunk.mass', mb.trunk.mass, 'robot.body_mass', robot.body_mass),
        ('thigh.mass + shank.mass + foot.mass', mb.leg_mass, 'robot.foot_mass', robot.foot_mass),
        ('trunk.pitch_inertia', mb.trunk.pitch_inertia, 'robot.body_pitch_inertia',
         robot.body_pitch_inertia),
        ('foot.length', mb.foot.length, 'robot.sole_length', robot.sole_length),
    )
    for name, value, ref_name, ref in checks:
        if not _close(value, ref):
            raise ConfigError(f'multibody {name} = {value:g} must equal {ref_name} = {ref:g}')
    if mb.foot.sole_mass >= mb.foot.mass:
        raise ConfigError('multibody foot.sole_mass must be below foot.mass')
    if mb.foot.ankle_height < mb.foot.height:
        raise ConfigError('multibody foot.ankle_height must be >= foot.height '
                          '(the ankle axis sits above the foot box)')
    if mb.simulation.warmup_steps % 2:
        raise ConfigError('multibody simulation.warmup_steps must be even '
                          '(foothold parity decides which foot is which)')
    if mb.ground.plate_width > 2.0 * mb.trunk.hip_lateral_offset:
        raise ConfigError('multibody ground.plate_width must not exceed 2 hip_lateral_offset '
                          '(the two plate lanes would overlap)')
    if mb.contact.impedance_min > mb.contact.impedance_max + 1e-12:
        # MuJoCo allows d0 > dwidth, but then the contact stiffens as it unloads.
        raise ConfigError('multibody contact.impedance_min must not exceed impedance_max')
    hip_height = robot.body_height - mb.trunk.com_above_hip - mb.foot.ankle_height
    if hip_height >= mb.leg_length * mb.simulation.max_reach:
        raise ConfigError(
            f'the hip ({hip_height:.3f} m above the ankle) is out of reach of the '
            f'{mb.leg_length:.3f} m leg at max_reach = {mb.simulation.max_reach}')


def load_multibody_config(config, path: str | None = None,
                          overrides: Mapping[str, Mapping[str, Any]] | None = None
                          ) -> MultibodyConfig:
    """Load the packaged defaults, merge ``path`` and ``overrides``, validate them."""
    layers = [_read(path)] if path is not None else []
    return from_dict(merge_layers(_read(default_multibody_path()), layers, overrides,
                                  what='multibody'), config)


def plate_range(n_footholds: int) -> range:
    """Footholds J that get a plate: J = -2 (behind the start) ... n_footholds - 1."""
    return range(-2, n_footholds)


# Plate bodies in the model at a time. In multibody step K the feet stand on footholds
# K - 1 .. K + 1; a stumble reaches one plate further. MuJoCo's kinematics and
# broadphase visit every body at every physics step, though: with one body per foothold
# a 300-step walk stepped at a third of the speed of a 20-step one. So a window of
# PLATE_SLOTS plates from K - PLATE_LOOK_BEHIND on slides along with the walk. The slots
# stay in foothold order (slot i holds plate J0 + i, J0 even), so MuJoCo meets the
# touching plates in the same body order, and makes the same contacts in the same order,
# as with every plate present: the walk is bit for bit the same (tested).
PLATE_SLOTS = 12
PLATE_LOOK_BEHIND = 4


def _f(x: float) -> str:
    return f'{x:.9g}'


def build_mjcf(mb: MultibodyConfig, config, timestep: float, n_footholds: int,
               plate_slots: int | None = None) -> str:
    """MJCF text of the biped and its ground plates (mocap bodies, placed per run).

    Plate J covers world x in [(J-1)s, (J+1)s] in lane J mod 2: the swing foot
    travelling from foothold J-2 to J crosses the plate edge at x = (J-1)s at mid
    swing, near its apex, like the plate switch of the three-mass model. The model
    has ``plate_slots`` plate bodies (None: one per foothold, n_footholds + 2), slot
    i at plate J = i - 2 until ``CompiledBiped.place_plates`` moves the window.
    """
    s = config.walking.step_length
    tr, th, sh, ft = mb.trunk, mb.thigh, mb.shank, mb.foot
    c = mb.contact
    # Same solref/solimp on both geoms of a pair, so MuJoCo's mixing leaves them unchanged.
    soft = (f'friction="{_f(c.friction)} 0.005 0.0001" condim="3" '
            f'solref="{_f(c.timeconst)} {_f(c.dampratio)}" '
            f'solimp="{_f(c.impedance_min)} {_f(c.impedance_max)} {_f(c.impedance_width)}"')
    box_z = -(ft.ankle_height - 0.5 * ft.height)      # foot box centre below the ankle
    # The sole is a plate on a vertical spring-damper under the foot; the plate meets the
    # ground through MuJoCo's (near-)hard contacts. The spring gives each foot a vertical
    # compliance in N/m like the three-mass model's contact, the hard contact keeps the
    # sole flat under a CoP shift (a distributed sole as soft as k_c would rock by ~0.1
    # rad under the 80 N m stabiliser torque).
    k_c, d_c = c.sole_stiffness, c.sole_damping
    sole_inertia = ft.sole_mass * (ft.length ** 2 + ft.height ** 2) / 12.0

    def inertial(mass, iyy, z, long_axis):
        # Pitch inertia Iyy as configured; the other two only have to be valid.
        if long_axis == 'x':
            diag = (0.2 * iyy, iyy, iyy)
        else:
            diag = (iyy, iyy, 0.2 * iyy)
        return (f'<inertial pos="0 0 {_f(z)}" mass="{_f(mass)}" '
                f'diaginertia="{_f(diag[0])} {_f(diag[1])} {_f(diag[2])}"/>')

    legs = []
    for i in (0, 1):
        y = tr.hip_lateral_offset * (1.0 if i == 0 else -1.0)
        legs.append(f'''
      <body name="thigh{i}" pos="0 {_f(y)} {_f(-tr.com_above_hip)}">
        <joint name="hip{i}" type="hinge" axis="0 1 0" armature="{_f(mb.servo.hip_armature)}"/>
        {inertial(th.mass, th.pitch_inertia, -th.com_from_joint, 'z')}
        <geom type="capsule" fromto="0 0 0 0 0 {_f(-th.length)}" size="0.04"/>
        <body name="shank{i}" pos="0 0 {_f(-th.length)}">
          <joint name="knee{i}" type="hinge" axis="0 1 0"
                 armature="{_f(mb.servo.knee_armature)}"/>
          {inertial(sh.mass, sh.pitch_inertia, -sh.com_from_joint, 'z')}
          <geom type="capsule" fromto="0 0 0 0 0 {_f(-sh.length)}" size="0.035"/>
          <body name="foot{i}" pos="0 0 {_f(-sh.length)}">
            <joint name="ankle{i}" type="hinge" axis="0 1 0"
                   armature="{_f(mb.servo.ankle_armature)}"/>
            {inertial(ft.mass - ft.sole_mass, ft.pitch_inertia, box_z, 'x')}
            <body name="sole{i}" pos="0 0 {_f(box_z)}">
              <joint name="spring{i}" type="slide" axis="0 0 1" stiffness="{_f(k_c)}"
                     damping="{_f(d_c)}"/>
              {inertial(ft.sole_mass, sole_inertia, 0.0, 'x')}
              <geom name="sole{i}" type="box"
                    size="{_f(0.5 * ft.length)} {_f(0.5 * ft.width)} {_f(0.5 * ft.height)}"
                    contype="{1 << i}" conaffinity="0" {soft}/>
            </body>
          </body>
        </body>
      </body>''')
    plates = []
    half_t = 0.5 * mb.ground.plate_thickness
    footholds = plate_range(n_footholds)
    slots = len(footholds) if plate_slots is None else min(plate_slots, len(footholds))
    for i, j in enumerate(footholds[:slots]):
        # Slot i starts as plate J = i - 2; slot parity = lane, so a slot keeps its lane.
        lane = j % 2
        y = tr.hip_lateral_offset * (1.0 if lane == 0 else -1.0)
        plates.append(
            f'    <body name="plate{i}" mocap="true" pos="{_f(j * s)} {_f(y)} {_f(-half_t)}">'
            f'<geom type="box" size="{_f(s)} {_f(0.5 * mb.ground.plate_width)} {_f(half_t)}" '
            f'contype="0" conaffinity="{1 << lane}" {soft}/></body>')
    servo = mb.servo
    gains = {'hip': (servo.hip_kp, servo.hip_kd), 'knee': (servo.knee_kp, servo.knee_kd),
             'ankle': (servo.ankle_kp, servo.ankle_kd)}
    actuators = []
    for name in JOINTS:
        kp, kd = gains[name[:-1]]
        if name.startswith('ankle'):
            # Ankle servo with a load-dependent weight α = ctrl in [0, 1] (1 = swing):
            # force = α (-kp q - kd q̇) (affine gain); its partner motor adds
            # α (kp q_ref + kd q̇_ref) - T_stab share. Inside MuJoCo, so the PD is evaluated
            # every physics step and its damping is integrated implicitly.
            actuators.append(f'    <general name="{name}" joint="{name}" gaintype="affine" '
                             f'gainprm="0 {_f(-kp)} {_f(-kd)}" biastype="none"/>')
            continue
        # force = ctrl + bias, bias = -kp q - kd q̇ (affine): ctrl carries kp q_ref + kd q̇_ref
        # (velocity feed-forward); the implicitfast integrator treats the -kd q̇ term
        # implicitly, so the stiff hip and knee damping stays stable.
        actuators.append(f'    <general name="{name}" joint="{name}" gaintype="fixed" '
                         f'gainprm="1" biastype="affine" biasprm="0 {_f(-kp)} {_f(-kd)}"/>')
    for i in (0, 1):
        actuators.append(f'    <motor name="ankle{i}_motor" joint="ankle{i}" gear="1"/>')
    trunk_box = max(0.05, tr.com_above_hip)
    return f'''<mujoco model="planar_biped">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option timestep="{_f(timestep)}" gravity="0 0 {_f(-GRAVITY)}" integrator="implicitfast"
          cone="elliptic"/>
  <default>
    <geom contype="0" conaffinity="0" rgba="0.6 0.6 0.7 1"/>
  </default>
  <worldbody>
{chr(10).join(plates)}
    <body name="trunk" pos="0 0 0">
      <joint name="root_x" type="slide" axis="1 0 0"/>
      <joint name="root_z" type="slide" axis="0 0 1"/>
      <joint name="root_pitch" type="hinge" axis="0 1 0"/>
      {inertial(tr.mass, tr.pitch_inertia, 0.0, 'z')}
      <geom type="box" size="0.1 {_f(tr.hip_lateral_offset + 0.05)} {_f(trunk_box)}"/>
{''.join(legs)}
    </body>
  </worldbody>
  <actuator>
{chr(10).join(actuators)}
  </actuator>
</mujoco>
'''


@dataclasses.dataclass
class CompiledBiped:
    """An MjModel of the biped with the indices the controller and the runner need."""

    mb: MultibodyConfig
    config: Any
    model: Any
    timestep: float
    n_footholds: int
    trunk_body: int
    sole_geoms: tuple[int, int]
    plate_mocap: np.ndarray           # mocap index of each plate slot
    plate_x: np.ndarray               # plate J's centre x at index J + 2 (as in the MJCF)
    lane_y: tuple[float, float]       # y of the plates of lane 0 and lane 1
    plate_half_thickness: float
    joint_qpos: np.ndarray            # qpos address of each of JOINTS
    joint_dof: np.ndarray             # qvel address of each of JOINTS
    spring_qpos: np.ndarray           # qpos address of the two sole springs (+ = compressed)

    @classmethod
    def build(cls, mb: MultibodyConfig, config, timestep: float, n_footholds: int,
              plate_slots: int | None = PLATE_SLOTS) -> 'CompiledBiped':
        """Generate the MJCF and compile it (mujoco is imported here, not at module import).

        ``plate_slots``: plate bodies in the model (None: one per foothold).
        """
        import mujoco
        model = mujoco.MjModel.from_xml_string(
            build_mjcf(mb, config, timestep, n_footholds, plate_slots))
        soles = tuple(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f'sole{i}')
                      for i in (0, 1))
        footholds = plate_range(n_footholds)
        n_slots = len(footholds) if plate_slots is None else min(plate_slots, len(footholds))
        plates = np.array([int(model.body_mocapid[mujoco.mj_name2id(
            model, mujoco.mjtObj.mjOBJ_BODY, f'plate{i}')]) for i in range(n_slots)])
        # The positions the MJCF text gives a plate (9 digits), so a moved plate sits
        # where the plate of a model with every plate present sits, to the bit.
        s = config.walking.step_length
        plate_x = np.array([float(_f(j * s)) for j in footholds])
        offset = mb.trunk.hip_lateral_offset
        lane_y = (float(_f(offset)), float(_f(-offset)))
        trunk = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, 'trunk')
        qpos, dof = [], []
        for k, name in enumerate(JOINTS):
            jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
            assert model.actuator_trnid[k, 0] == jid
            qpos.append(int(model.jnt_qposadr[jid]))
            dof.append(int(model.jnt_dofadr[jid]))
        springs = [int(model.jnt_qposadr[mujoco.mj_name2id(
            model, mujoco.mjtObj.mjOBJ_JOINT, f'spring{i}')]) for i in (0, 1)]
        total = float(np.sum(model.body_mass))
        if not math.isclose(total, mb.total_mass, rel_tol=1e-9):
            raise ConfigError(f'compiled model mass {total} != {mb.total_mass}')
        return cls(mb, config, model, timestep, n_footholds, trunk, soles, plates, plate_x,
                   lane_y, 0.5 * mb.ground.plate_thickness, np.array(qpos), np.array(dof),
                   np.array(springs))

    def first_plate(self, step: int) -> int:
        """First plate J0 of the window for multibody step ``step`` (even, within the walk)."""
        last = self.plate_x.size - self.plate_mocap.size - 2     # J0 of the final window
        first = step - PLATE_LOOK_BEHIND
        first -= first % 2
        return max(-2, min(first, last - last % 2))

    def place_plates(self, data, heights: np.ndarray, first: int = -2) -> None:
        """Put slot i at plate J = ``first`` + i, its top at ``heights[J + 1]`` (else 0)."""
        for i, mocap in enumerate(self.plate_mocap):
            j = first + i
            top = heights[j + 1] if 0 <= j + 1 < heights.size else 0.0
            data.mocap_pos[mocap, 0] = self.plate_x[j + 2]
            data.mocap_pos[mocap, 1] = self.lane_y[j % 2]
            data.mocap_pos[mocap, 2] = top - self.plate_half_thickness
