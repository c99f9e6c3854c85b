"""Procedural towns for the render stage: MuJoCo MjSpec worlds with an ego car, traffic and pedestrians.

Four towns mirror EventScape's use of CARLA (towns 1-3 train, town 5 validation and test). Each map
is fixed by a constant per-town map seed, as CARLA's maps are; a sequence's seed draws the weather,
the ego route and its speeds and stops, traffic, pedestrians and which parking slots hold cars.

Town styles
-----------
* **Town 1 - downtown grid.** 7 x 7 blocks of 75 m: one lane each way plus parking lanes, two
  two-lane avenues, 4 m sidewalks, zebra crossings and traffic lights at every junction, contiguous
  brick / glass-office / concrete facades of 10-95 m with setback towers, street lights, planters
  and bins, parked cars along the curbs.
* **Town 2 - suburb with curved streets.** A jittered, pruned 6 x 6 grid (95 m) whose streets
  bow sideways; narrow sidewalks, detached houses with gable roofs and front yards, picket fences
  and hedges, driveways with cars, many trees, stop signs.
* **Town 3 - industrial / arterial district.** 5 x 5 grid of 130 m: two-lane-each-way arterials with
  double yellow lines and guardrails, side streets with parking; warehouses of corrugated metal
  and concrete set back behind block walls, rooftop chimneys, power-pole-like street lights.
* **Town 5 - mixed, two areas.** One map whose "val" area (west: downtown core, curved suburb to
  its east, a river beyond) and "test" area (east, across a 1.6 km river/park strip: an industrial
  estate and another downtown) share no geometry; ``build_scene(5, split=...)`` builds one area.
  Its layouts come from their own map seed and differ from towns 1-3.

Every geom carries its CARLA semantic class in ``geom_user[:, 0]``. Roads, lane markings, sidewalks
and curbs are separate geoms; only the ground plane and the ego car's wheels take part in contact.
The world is rich in texture (asphalt noise and cracks, tiled sidewalks, window grids, bark,
foliage, grass) because events come only from brightness changes.

Vehicle frame: origin on the ground midway between the axles, x forward, y left, z up.
"""

import math
from dataclasses import asdict, dataclass, field

import mujoco
import numpy as np

from eventsim.errors import ConfigError, SceneError
from scenes.driver import Driver, DriverPlan, make_route, speed_profile
from scenes.layout import AREAS, MAP_SEEDS, town_layout
from scenes.textures import png
from scenes.town import G, car_geoms, material_spec, parked_cars, town_plan
from scenes.vehicle import CAMERA_NAME, EGO_BODY, add_ego_car
from scenes.weather import draw_weather

__all__ = ["TOWNS", "CLASSES", "SKY_CLASS", "TOWN_STYLES", "CameraConfig", "town_split", "build_scene", "Scene", "Driver"]

TOWNS: tuple[int, ...] = (1, 2, 3, 5)
CLASSES: dict[int, str] = {
    0: "unlabeled", 1: "building", 2: "fence", 3: "other", 4: "pedestrian", 5: "pole", 6: "roadline", 7: "road",
    8: "sidewalk", 9: "vegetation", 10: "vehicle", 11: "wall", 12: "trafficsign", 13: "sky", 14: "ground",
    15: "bridge", 16: "railtrack", 17: "guardrail", 18: "trafficlight", 19: "static", 20: "dynamic", 21: "water",
    22: "terrain",
}
SKY_CLASS = 13
TOWN_STYLES = {1: "downtown grid", 2: "suburb, curved streets", 3: "industrial / arterial", 5: "mixed"}
EXTENT_M = 100.0
N_TRAFFIC = {1: 14, 2: 10, 3: 12, 5: 12}
N_PEDS = {1: 36, 2: 18, 3: 14, 5: 26}
# The ego car's first stop is at the first intersection past this arc length: far enough that a
# sequence rendered after the lead-in (eventsim.render.config) opens with the car at speed.
FIRST_STOP_AFTER_M = 80.0
PARKED_FRACTION = {1: 0.08, 2: 0.35, 3: 0.12, 5: 0.15}


@dataclass(frozen=True)
class CameraConfig:
    """The ego camera: image size, horizontal field of view, mount pose in the vehicle frame (m, deg)."""

    width: int = 512
    height: int = 256
    hfov_deg: float = 90.0
    mount_pos_m: tuple = (1.0, 0.0, 1.6)
    mount_pitch_deg: float = 0.0

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or v < 8 or v > 4096:
                raise ConfigError(f"CameraConfig.{name} must be an integer in [8, 4096], got {v!r}")
        if not 10.0 <= float(self.hfov_deg) <= 170.0:
            raise ConfigError(f"CameraConfig.hfov_deg must be in [10, 170] degrees, got {self.hfov_deg!r}")
        if len(self.mount_pos_m) != 3:
            raise ConfigError(f"CameraConfig.mount_pos_m must be (x, y, z) metres, got {self.mount_pos_m!r}")
        if not -45.0 <= float(self.mount_pitch_deg) <= 45.0:
            raise ConfigError(f"CameraConfig.mount_pitch_deg must be in [-45, 45], got {self.mount_pitch_deg!r}")
        object.__setattr__(self, "mount_pos_m", tuple(float(v) for v in self.mount_pos_m))

    @property
    def fovy_deg(self) -> float:
        """Vertical field of view: 2 atan(tan(hfov / 2) * height / width)."""
        return math.degrees(2 * math.atan(math.tan(math.radians(self.hfov_deg) / 2) * self.height / self.width))

    def to_dict(self) -> dict:
        d = asdict(self)
        d["mount_pos_m"] = list(self.mount_pos_m)
        d["fovy_deg"] = self.fovy_deg
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "CameraConfig":
        return cls(**{k: d[k] for k in ("width", "height", "hfov_deg", "mount_pos_m", "mount_pitch_deg") if k in d})


def _check_town(town) -> None:
    if town not in TOWNS:
        raise SceneError(f"unknown town {town!r}: valid towns are {', '.join(map(str, TOWNS))}")


def town_split(town: int, index: int) -> str:
    """The split of sequence ``index`` of ``town``: train for towns 1-3; town 5 even -> val, odd -> test."""
    _check_town(town)
    if town != 5:
        return "train"
    return "val" if int(index) % 2 == 0 else "test"


@dataclass
class Scene:
    """A built world, not yet simulated: the MjSpec, the drawn weather, and JSON-able metadata."""

    spec: mujoco.MjSpec
    weather: dict
    meta: dict
    _plan: DriverPlan = field(repr=False)
    _layout: object = field(repr=False)

    def compile(self) -> mujoco.MjModel:
        return self.spec.compile()

    def make_driver(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> Driver:
        """The controller of this scene's ego car and traffic; ``rng`` jitters the controller's tuning."""
        return Driver(model, data, self._plan, self._layout, rng)


# --- spec assembly --------------------------------------------------------------------------------

def _quat(yaw: float, roll: float = 0.0) -> list:
    cy, sy, cr, sr = math.cos(yaw / 2), math.sin(yaw / 2), math.cos(roll / 2), math.sin(roll / 2)
    return [cy * cr, cy * sr, sy * sr, sy * cr]  # qz(yaw) * qx(roll)


_KIND = {"box": mujoco.mjtGeom.mjGEOM_BOX, "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER, "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
         "ellipsoid": mujoco.mjtGeom.mjGEOM_ELLIPSOID, "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE}


class _Materials:
    def __init__(self, spec: mujoco.MjSpec):
        self.spec, self.mats, self.texs = spec, set(), set()

    def __call__(self, mat: str) -> str:
        name = "m:" + mat
        if mat not in self.mats:
            tex, uniform, rep, emission = material_spec(mat)
            if tex not in self.texs:
                self.spec.assets[f"{tex}.png"] = png(tex)
                self.spec.add_texture(name=tex, type=mujoco.mjtTexture.mjTEXTURE_2D, file=f"{tex}.png")
                self.texs.add(tex)
            m = self.spec.add_material(name=name, texuniform=uniform, texrepeat=list(rep), specular=0.05, shininess=0.1,
                                       emission=emission)
            m.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex
            self.mats.add(mat)
        return name


def _add(body, g: G, mats: _Materials, pos=None) -> None:
    geom = body.add_geom(type=_KIND[g.kind], size=list(g.size), pos=list(pos if pos is not None else g.pos),
                         quat=_quat(g.yaw, g.roll), material=mats(g.mat), rgba=list(g.rgba), contype=0, conaffinity=0)
    geom.userdata = [g.cls]


def _visual(spec: mujoco.MjSpec, camera: CameraConfig, w: dict) -> None:
    v = spec.visual
    v.global_.offwidth = max(camera.width, 640)
    v.global_.offheight = max(camera.height, 480)
    v.quality.offsamples = 0
    v.quality.numquads = 1
    v.quality.numslices = 12
    v.quality.numstacks = 6
    v.quality.shadowsize = 1024
    v.headlight.active = 0
    spec.stat.extent = EXTENT_M
    spec.stat.center = [0.0, 0.0, 0.0]
    v.map.znear = 0.1 / EXTENT_M
    v.map.zfar = 2500.0 / EXTENT_M
    v.map.fogstart = w["fog_start_m"] / EXTENT_M
    v.map.fogend = w["fog_end_m"] / EXTENT_M
    v.map.haze = w["haze"]
    v.rgba.fog = [*w["fog_rgb"], 1.0]
    v.rgba.haze = [*w["sky_horizon"], 1.0]
    spec.add_texture(name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX, builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
                     rgb1=list(w["sky_zenith"]), rgb2=list(w["sky_horizon"]), width=256, height=1536)
    spec.worldbody.add_light(name="sun", type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, dir=w["sun_dir"], pos=[0, 0, 500],
                                   castshadow=False, diffuse=w["sun_diffuse"], ambient=[0, 0, 0], specular=[0.15] * 3)
    spec.worldbody.add_light(name="fill", type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, dir=[0.3, 0.2, -1.0], pos=[0, 0, 500],
                             castshadow=False, diffuse=w["fill_diffuse"], ambient=w["ambient"], specular=[0, 0, 0])


def _driver_plan(L, plan, rng_route, rng_traffic, rng_peds) -> DriverPlan:
    ego, _ = make_route(L, rng_route, 4000.0, first_turns=1)
    n_legs = len(ego.node_s) + 1
    cruise = rng_route.uniform(5.0, 15.0, n_legs)
    profile = speed_profile(ego, cruise)
    stops, dwell = [], []
    for k, s in enumerate(ego.node_s):
        first = not stops and s > FIRST_STOP_AFTER_M
        if first or (stops and rng_route.random() < 0.3):
            stops.append(s - 1.0)
            dwell.append(rng_route.uniform(1.5, 4.0))
    traffic = []
    start = ego.xy[0]
    tries = 0
    while len(traffic) < N_TRAFFIC[L.town] and tries < 200:
        tries += 1
        route, _ = make_route(L, rng_traffic, 1500.0)
        if np.linalg.norm(route.xy[0] - start) < 40.0 or any(np.linalg.norm(route.xy[0] - t[0].xy[0]) < 15.0 for t in traffic):
            continue
        prof = speed_profile(route, rng_traffic.uniform(6.0, 11.0, len(route.node_s) + 1), v_max=11.0)
        traffic.append((route, prof, 0.0))
    peds = []
    sw = plan.sidewalks
    for _ in range(N_PEDS[L.town]):
        a, b = sw[int(rng_peds.integers(len(sw)))]
        seg = np.linalg.norm(b - a)
        f0 = rng_peds.uniform(0, max(0.0, 1 - 40 / max(seg, 1e-6)))
        f1 = min(1.0, f0 + rng_peds.uniform(15, 40) / max(seg, 1e-6))
        p0, p1 = a + f0 * (b - a), a + f1 * (b - a)
        peds.append([*p0, *p1, rng_peds.uniform(0.9, 1.6), rng_peds.uniform(0, 2), rng_peds.uniform(-0.6, 0.6)])
    return DriverPlan(ego, profile, np.asarray(stops), np.asarray(dwell), traffic, np.asarray(peds, float).reshape(-1, 7))


def _area(town: int, split: str | None) -> str:
    if town != 5:
        if split not in (None, "train"):
            raise SceneError(f"town {town} has only the 'train' split, got split={split!r}")
        return "main"
    if split is None:
        split = "val"
    if split not in ("val", "test"):
        raise SceneError(f"town 5 holds the 'val' and 'test' splits, got split={split!r}")
    return split


def build_scene(town: int, *, seed: int, camera: CameraConfig, split: str | None = None) -> Scene:
    """Build the world of one sequence (see the module docstring). Raises SceneError for a bad town/split."""
    _check_town(town)
    area = _area(town, split)
    L = town_layout(town, area)
    plan = town_plan(town, area)
    ss = np.random.SeedSequence([int(seed) & ((1 << 63) - 1), town])
    r_weather, r_route, r_traffic, r_peds, r_parked = (np.random.default_rng(s) for s in ss.spawn(5))
    weather = draw_weather(r_weather)

    spec = mujoco.MjSpec()
    spec.modelname = f"town{town:02d}_{area}"
    spec.compiler.degree = False
    spec.nuser_geom = 1
    spec.option.timestep = 0.001
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    _visual(spec, camera, weather)
    mats = _Materials(spec)

    ground_cls = 22 if L.ground == "grass" else 14
    ground = spec.worldbody.add_geom(name="ground", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 1], material=mats(L.ground),
                                     contype=1, conaffinity=1, friction=[1.0, 0.005, 0.0001])
    ground.userdata = [ground_cls]
    for g in plan.geoms:
        _add(spec.worldbody, g, mats)
    parked = parked_cars(plan, r_parked, PARKED_FRACTION[town])
    for g in parked:
        _add(spec.worldbody, g, mats)

    dplan = _driver_plan(L, plan, r_route, r_traffic, r_peds)
    for i, _ in enumerate(dplan.traffic):
        body = spec.worldbody.add_body(name=f"traffic_{i}", mocap=True, pos=[0, 0, -50])
        for g in car_geoms(r_traffic):
            _add(body, g, mats)
    for i in range(len(dplan.peds)):
        body = spec.worldbody.add_body(name=f"ped_{i}", mocap=True, pos=[0, 0, -50])
        shirt = (*r_peds.uniform(0.2, 1.0, 3), 1.0)
        _add(body, G("capsule", (0.19, 0.5, 0), (0, 0, 0.0), 0.0, "person", shirt, 4), mats, pos=[0, 0, 0.75])
        skin = (*np.array([0.95, 0.75, 0.6]) * r_peds.uniform(0.5, 1.0), 1.0)
        _add(body, G("sphere", (0.12, 0, 0), (0, 0, 0), 0.0, "person", skin, 4), mats, pos=[0, 0, 1.55])
    add_ego_car(spec, camera)

    n_static = 1 + len(plan.geoms)
    classes = {}
    for g in plan.geoms:
        classes[CLASSES[g.cls]] = classes.get(CLASSES[g.cls], 0) + 1
    meta = {
        "town": town,
        "style": TOWN_STYLES[town],
        "area": area,
        "split": "train" if town != 5 else area,
        "map_seed": MAP_SEEDS[town],
        "seed": int(seed),
        "geoms_static": n_static,
        "geoms_parked_cars": len(parked),
        "static_classes": classes,
        "n_traffic": len(dplan.traffic),
        "n_pedestrians": len(dplan.peds),
        "n_stops_planned": len(dplan.stops),
        "route_length_m": float(dplan.ego.length),
        "static_bbox_m": list(plan.bbox),
        "camera": camera.to_dict(),
        "ego_body": EGO_BODY,
        "camera_name": CAMERA_NAME,
        "vehicle_frame": "origin on the ground midway between the axles, x forward, y left, z up",
        "areas": list(AREAS[town]),
    }
    return Scene(spec, weather, meta, dplan, L)


