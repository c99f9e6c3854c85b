"""The scene builder: one sequence's world as an MjSpec, with the plan its driver follows.

Geoms are added in a fixed order (ground, the town's static plan, the far field, the lamps' light
pools when lit, parked cars, traffic bodies, pedestrian bodies, the ego car with its headlights, the
sun's anchor, and a sleeping body that spares the physics step the static geoms) and every random draw comes from its own stream of the sequence seed (weather,
route, traffic, pedestrians, parked cars, textures, light cycles; the far field seeds its own from
the same inputs), so a world is a pure function of (town, split, seed, camera). Tagged plan geoms
(traffic-light lamps, stop signs, crossings) are named by their tags, so the driver finds them.
"""

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from scenes.camera import CAMERA_NAME, CameraConfig
from scenes.classes import CLASSES, SemanticClass
from scenes.config import N_PEDS, N_TRAFFIC, PARKED_FRACTION, TOWN_STYLES, split_area
from scenes.driver import EGO_START_M, Driver, DriverPlan
from scenes.farfield import far_field
from scenes.layout import AREAS, MAP_SEEDS, Layout, town_layout
from scenes.pedestrians import add_pedestrian_bodies, plan_pedestrians
from scenes.signals import draw_signals
from scenes.textures import finish, pick_variant, png
from scenes.town import ROAD_Z, SIDEWALK_Z, G, Plan, car_geoms, material_spec, parked_cars, tagged, town_plan
from scenes.traffic import DS, LINE_BEFORE_M, Route, make_route
from scenes.vehicle import EGO_BODY, add_ego_car
from scenes.weather import draw_weather

__all__ = ["Scene", "build_scene", "EXTENT_M"]

# MuJoCo's unit of visual distance (stat.extent): fog and clip planes are written in it.
EXTENT_M = 100.0
ZFAR_M = 2500.0
# The sun's shadow box: +-SHADOW_HALF_M around a point SUN_AHEAD_M ahead of the ego car, SHADOW_SIZE texels
# across (10 cm texels); the light stands SUN_DISTANCE_M up its beam, above the tallest building.
SHADOW_HALF_M = 50.0
SHADOW_SIZE = 1024
SUN_AHEAD_M = 30.0
SUN_DISTANCE_M = 400.0
# The street-lamp head's material name in town plans, and the builder's material for it (glowing with street_lamps).
LAMP = "lamp"
LAMP_MATERIAL = "m:lamp"
# A lamp's light pool (drawn with street_lamps): half length along the kerb, depth into the road, reach behind the
# head over the sidewalk, the curb's width (left bare), colour and opacity.
POOL_HALF_LEN_M = 5.0
POOL_ROAD_M = 3.5
POOL_BEHIND_M = 1.0
CURB_M = 0.24
POOL_RGB = (1.0, 0.85, 0.6)
POOL_ALPHA = 0.15


@dataclass
class Scene:
    """A built world, not yet simulated: the MjSpec, the drawn weather, and JSON-able metadata."""

    spec: mujoco.MjSpec
    weather: dict
    meta: dict
    _plan: DriverPlan = field(repr=False)
    _layout: Layout = field(repr=False)

    def compile(self) -> mujoco.MjModel:
        """The compiled model; the spec stays editable, so this may be called again."""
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
    """Adds each material (and its texture) to the spec the first time a geom asks for it; returns its name.

    The sequence's texture stream draws one key; each (texture, slot) of a material name takes the
    variant :func:`scenes.textures.pick_variant` gives that key, and the weather's finish (wet, lit
    windows) picks the image and the material's scalars. Texture images cost time once per process
    and variant (cached in scenes.textures).
    """

    def __init__(self, spec: mujoco.MjSpec, rng: np.random.Generator, weather: dict) -> None:
        self.spec, self.weather, self.mats, self.texs = spec, weather, set(), set()
        self.key = int(rng.integers(1 << 32))

    def __call__(self, mat: str) -> str:
        name = "m:" + mat
        if mat not in self.mats:
            tex, slot, uniform, rep, emission = material_spec(mat)
            look = finish(tex, self.weather)
            variant = pick_variant(self.key, tex, slot)
            tname = f"{look.texture}#{variant}"
            if tname not in self.texs:
                self.spec.assets[f"{tname}.png"] = png(look.texture, variant, look.darken)
                self.spec.add_texture(name=tname, type=mujoco.mjtTexture.mjTEXTURE_2D, file=f"{tname}.png")
                self.texs.add(tname)
            m = self.spec.add_material(name=name, texuniform=uniform, texrepeat=list(rep), specular=look.specular,
                                       shininess=look.shininess, emission=max(emission, look.emission))
            m.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tname
            self.mats.add(mat)
        return name


# Flat surfaces cast no shadow anyone sees; leaving them out of the shadow map saves its draws.
_FLAT = frozenset({SemanticClass.ROAD, SemanticClass.ROADLINE, SemanticClass.SIDEWALK, SemanticClass.GROUND,
                   SemanticClass.WATER})


def _add(body: mujoco.MjsBody, g: G, mats: _Materials | None, pos: list | None = None, castshadow: bool | None = None) -> None:
    """Add a visual-only geom (no contact) with its class in the user data, named by its tag if it has one
    (the driver finds lamps by name); flat classes cast no shadow unless ``castshadow`` says otherwise. The
    street-lamp head takes the builder's own lamp material; without ``mats`` (a physics-only world) none."""
    material = "" if mats is None else LAMP_MATERIAL if g.mat == LAMP else mats(g.mat)
    geom = body.add_geom(type=_KIND[g.kind], size=list(g.size), pos=list(pos if pos is not None else g.pos),
                         quat=_quat(g.yaw, g.roll), material=material, rgba=list(g.rgba), contype=0, conaffinity=0)
    if g.tag:
        geom.name = g.tag
    geom.castshadow = (g.cls not in _FLAT) if castshadow is None else castshadow
    geom.userdata = [g.cls]


def _visual(spec: mujoco.MjSpec, camera: CameraConfig, w: dict) -> None:
    """Off-screen buffer, clip planes, fog, shadow map, sky, the fill light and the lamp material of weather ``w``."""
    v = spec.visual
    v.global_.offwidth = max(camera.width, 640)
    v.global_.offheight = max(camera.height, 480)
    v.quality.offsamples = 0
    v.quality.numquads = 1
    v.quality.numslices = 12
    v.quality.numstacks = 6
    v.quality.shadowsize = SHADOW_SIZE
    v.headlight.active = 0
    spec.stat.extent = EXTENT_M
    spec.stat.center = [0.0, 0.0, 0.0]
    v.map.znear = 0.1 / EXTENT_M
    v.map.zfar = ZFAR_M / EXTENT_M
    # No fog: its range lies past the far plane, so even with MuJoCo's fog flag on nothing fades.
    fog0, fog1 = (w["fog_start_m"], w["fog_end_m"]) if w["fog_start_m"] is not None else (ZFAR_M, 2 * ZFAR_M)
    v.map.fogstart = fog0 / EXTENT_M
    v.map.fogend = fog1 / EXTENT_M
    v.map.shadowclip = SHADOW_HALF_M / EXTENT_M
    v.map.haze = w["haze"]
    v.rgba.fog = [*w["fog_rgb"], 1.0]
    v.rgba.haze = [*w["sky_horizon"], 1.0]
    spec.add_texture(name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX, builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
                     rgb1=list(w["sky_zenith"]), rgb2=list(w["sky_horizon"]), width=256, height=1536)
    spec.worldbody.add_light(name="fill", type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, dir=[0.3, 0.2, -1.0], pos=[0, 0, 500],
                             castshadow=False, diffuse=w["fill_diffuse"], ambient=w["ambient"], specular=[0, 0, 0])
    glow = w["lamp_glow"]
    spec.add_material(name=LAMP_MATERIAL, rgba=[1.0, 0.88, 0.65, 1.0] if w["street_lamps"] else [0.75, 0.75, 0.72, 1.0],
                      emission=glow, specular=0.3, shininess=0.5)


def _add_sun(spec: mujoco.MjSpec, w: dict) -> None:
    """The key light (sun or moon), shadow-casting, carried by an anchor ahead of the ego car.

    MuJoCo's shadow of a directional light covers +-shadowclip * extent around the light's position,
    across its direction. With mode track the light keeps its world direction and its world offset
    from the anchor, a massless child of the ego body SUN_AHEAD_M ahead of it, so the shadowed box
    travels with the car and covers more of the road ahead than behind. The sun carries no ambient:
    the regular pass leaves shadow-casting lights out, and the fill light lights the shadows.
    """
    anchor = spec.body(EGO_BODY).add_body(name="sun_anchor", pos=[SUN_AHEAD_M, 0.0, 0.0])
    pos = -np.asarray(w["sun_dir"]) * SUN_DISTANCE_M
    anchor.add_light(name="sun", type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, dir=w["sun_dir"], pos=pos.tolist(),
                     mode=mujoco.mjtCamLight.mjCAMLIGHT_TRACK, castshadow=True, diffuse=w["sun_diffuse"], ambient=[0, 0, 0],
                     specular=[0.15] * 3)


# --- what moves: the ego route, traffic, pedestrians ---------------------------------------------------

# Traffic cars start at least this far from the ego car and from each other, and clear of their first stop line.
TRAFFIC_CLEAR_EGO_M = 40.0
TRAFFIC_CLEAR_M = 15.0
ROUTE_EGO_M = 4000.0
ROUTE_TRAFFIC_M = 600.0  # extended on demand (scenes.traffic)


def _traffic(L: Layout, rng: np.random.Generator, ego_start: np.ndarray) -> tuple[list[Route], np.ndarray]:
    """Routes of the other cars and where on them each starts: inside its first lane, past the crossing at the
    lane's start, before its first stop line, clear of the ego car's start and of each other."""
    routes, s0 = [], []
    for _ in range(200):
        if len(routes) == N_TRAFFIC[L.town]:
            break
        route = make_route(L, rng, ROUTE_TRAFFIC_M)
        first_end = route.node_s[0] - LINE_BEFORE_M - 3.0 if len(route.node_s) else route.length - 3.0
        s = rng.uniform(EGO_START_M, max(EGO_START_M, first_end))
        p = route.xy[int(s / DS)]
        if np.linalg.norm(p - ego_start) < TRAFFIC_CLEAR_EGO_M or any(
                np.linalg.norm(p - r.xy[int(q / DS)]) < TRAFFIC_CLEAR_M for r, q in zip(routes, s0)):
            continue
        routes.append(route)
        s0.append(s)
    return routes, np.asarray(s0, float)


def _stop_signs(plan: Plan) -> frozenset:
    """(node, road) of every approach with a stop sign (the plan's stop/{node}/{road} tags)."""
    return frozenset((node, road) for _, node, road, _ in tagged(plan, "stop"))


# --- the world ------------------------------------------------------------------------------------------

def _new_spec(town: int, area: str, camera: CameraConfig, weather: dict) -> mujoco.MjSpec:
    """An empty world: the model name, physics options and the look of ``weather``."""
    spec = mujoco.MjSpec()
    spec.modelname = f"town{town:02d}_{area}"
    spec.compiler.degree = False
    spec.nuser_geom = 1
    spec.option.timestep = 0.001
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    _visual(spec, camera, weather)
    return spec


def _add_ground(spec: mujoco.MjSpec, L: Layout, mats: _Materials | None) -> None:
    """The ground plane, the one world geom the wheels touch."""
    ground_cls = SemanticClass.TERRAIN if L.ground == "grass" else SemanticClass.GROUND
    material = mats(L.ground) if mats is not None else ""
    ground = spec.worldbody.add_geom(name="ground", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 1], material=material,
                                     contype=1, conaffinity=1, friction=[1.0, 0.005, 0.0001])
    ground.userdata = [ground_cls]


def _static_poses_once(spec: mujoco.MjSpec) -> None:
    """Have MuJoCo compute the static geoms' poses once, at reset, rather than at every step.

    mj_kinematics places every geom at every step, the town's thousands of static ones included:
    48 of the 53 us of a physics step on town 3. With sleeping enabled it skips the static bodies'
    geoms whenever some tree is asleep, so one is: a body with no geom, far below the ground,
    initialised asleep, which nothing can wake (it touches nothing and no constraint holds it). The
    ego car is never allowed to sleep. Every other number of the drive is computed as before, bit for
    bit (tests/test_scenes_driver.py); a lead-in step costs a third less.
    """
    spec.option.enableflags |= int(mujoco.mjtEnableBit.mjENBL_SLEEP)
    spec.body(EGO_BODY).sleep = mujoco.mjtSleepPolicy.mjSLEEP_NEVER
    sleeper = spec.worldbody.add_body(name="static_poses_once", pos=[0.0, 0.0, -1000.0], mass=1.0, inertia=[1.0, 1.0, 1.0])
    sleeper.add_joint(type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0.0, 0.0, 1.0])
    sleeper.sleep = mujoco.mjtSleepPolicy.mjSLEEP_INIT


def _car_size(geoms: list[G]) -> tuple[float, float, float]:
    """Full length, width and height of a car drawn at the origin facing +x (boxes and rolled wheel cylinders)."""
    length = max(2 * g.size[0] if g.kind == "box" else 2 * (abs(g.pos[0]) + g.size[0]) for g in geoms)
    width = max(2 * g.size[1] for g in geoms)
    height = max(g.pos[2] + (g.size[2] if g.kind == "box" else g.size[0]) for g in geoms)
    return float(length), float(width), float(height)


def _add_traffic_bodies(spec: mujoco.MjSpec, n: int, mats: _Materials | None, rng: np.random.Generator) -> np.ndarray:
    """A mocap body per traffic car, parked below ground until the driver moves it; returns their sizes (n, 3)."""
    sizes = []
    for i in range(n):
        body = spec.worldbody.add_body(name=f"traffic_{i}", mocap=True, pos=[0, 0, -50])
        geoms = car_geoms(rng)
        for g in geoms:
            _add(body, g, mats)
        sizes.append(_car_size(geoms))
    return np.asarray(sizes, float).reshape(n, 3)


def _lamp_pools(plan: Plan, L: Layout, glow: float) -> list[G]:
    """Faint emissive decals where each street lamp's light falls: one on the road by the kerb, one on the sidewalk,
    as opaque as ``glow`` says (faint at dusk).

    MuJoCo's classic renderer lights per vertex with fixed-function GL, which has 8 lights, so a real
    light per lamp is impossible and a spot light would not show on a road box lit only at its
    corners; a translucent glowing patch under each head stands in for it. Each carries the class of
    the surface it lies on; the lit pass draws it without writing depth (it is transparent).
    """
    out = []
    rgba = (*POOL_RGB, POOL_ALPHA * glow)
    for head in (g for g in plan.geoms if g.mat == LAMP):
        p = np.asarray(head.pos[:2])
        u = np.array([math.cos(head.yaw), math.sin(head.yaw)])  # towards the road
        dist, half_w = L.road_distance(np.array([p, p + u]))
        if dist[0] - dist[1] < 0.9:  # by a junction the nearest road is not the lamp's: no pool rather than a wrong one
            continue
        kerb = float(dist[0] - half_w[0])  # head's distance from the kerb line, on the sidewalk side when > 0
        edge = p + u * kerb
        c = edge + u * POOL_ROAD_M / 2
        out.append(G("box", (POOL_HALF_LEN_M, POOL_ROAD_M / 2, 0.002), (float(c[0]), float(c[1]), ROAD_Z + 0.008), head.yaw,
                     LAMP, rgba, SemanticClass.ROAD))
        walk = kerb + POOL_BEHIND_M - CURB_M  # the sidewalk from just past the curb to a little behind the head
        if walk > 0.3:
            c = edge - u * (CURB_M + walk / 2)
            out.append(G("box", (POOL_HALF_LEN_M, walk / 2, 0.002), (float(c[0]), float(c[1]), SIDEWALK_Z + 0.025), head.yaw,
                         LAMP, rgba, SemanticClass.SIDEWALK))
    return out


def _static_classes(plan: Plan) -> dict[str, int]:
    """How many static geoms of each class name the plan holds, in order of first appearance."""
    classes: dict[str, int] = {}
    for g in plan.geoms:
        classes[CLASSES[g.cls]] = classes.get(CLASSES[g.cls], 0) + 1
    return classes


def build_scene(town: int, *, seed: int, camera: CameraConfig, split: str | None = None, visual: bool = True,
                preset: str | None = None) -> Scene:
    """Build the world of one sequence (see the module docstring). Raises SceneError for a bad town/split.

    ``preset``: the weather preset (:func:`scenes.config.sequence_preset` spreads them over the
    splits); None draws it from the seed. Either way the rest of the weather is drawn from the seed.

    ``visual=False`` builds the same sequence for physics alone (tests, statistics): no materials or
    textures, no far field, lamp pools or parked cars, and of the static plan only the tagged geoms
    (lamps, stop signs, crossings); everything that moves, and every draw, is as in the full world.
    """
    split, area = split_area(town, split)
    L = town_layout(town, area)
    plan = town_plan(town, area)
    ss = np.random.SeedSequence([int(seed) & ((1 << 63) - 1), town])
    r_weather, r_route, r_traffic, r_peds, r_parked, r_textures, r_signals = (np.random.default_rng(s) for s in ss.spawn(7))
    weather = draw_weather(r_weather, preset)

    spec = _new_spec(town, area, camera, weather)
    mats = _Materials(spec, r_textures, weather) if visual else None
    _add_ground(spec, L, mats)
    for g in plan.geoms if visual else [g for g in plan.geoms if g.tag]:
        _add(spec.worldbody, g, mats)
    far = far_field(town, area, seed) if visual else []
    for g in far:
        _add(spec.worldbody, g, mats, castshadow=False)  # outside the shadow box
    pools = _lamp_pools(plan, L, weather["lamp_glow"]) if weather["street_lamps"] and visual else []
    for g in pools:
        _add(spec.worldbody, g, mats, castshadow=False)
    parked = parked_cars(plan, r_parked, PARKED_FRACTION[town]) if visual else []
    for g in parked:
        _add(spec.worldbody, g, mats)
    ego = make_route(L, r_route, ROUTE_EGO_M, first_turns=1)
    routes, s0 = _traffic(L, r_traffic, ego.xy[int(EGO_START_M / DS)])
    extend_seed = int(r_traffic.integers(1 << 63))
    sizes = _add_traffic_bodies(spec, len(routes), mats, r_traffic)
    peds = plan_pedestrians(L, plan, N_PEDS[town], r_peds)
    add_pedestrian_bodies(spec, peds, lambda body, g, pos: _add(body, g, mats, pos), r_peds)
    dplan = DriverPlan(ego, routes, s0, sizes, extend_seed, draw_signals(L, plan, r_signals), _stop_signs(plan), plan, peds)
    add_ego_car(spec, camera, headlights=weather["headlights"])
    _add_sun(spec, weather)
    _static_poses_once(spec)

    meta = {
        "town": town,
        "style": TOWN_STYLES[town],
        "area": area,
        "split": split,
        "map_seed": MAP_SEEDS[town],
        "seed": int(seed),
        "geoms_static": 1 + len(plan.geoms),  # the ground and the plan
        "geoms_far_field": len(far),
        "geoms_lamp_pools": len(pools),
        "geoms_parked_cars": len(parked),
        "static_classes": _static_classes(plan),
        "n_traffic": len(dplan.traffic),
        "n_pedestrians": len(peds),
        "n_signals": len(dplan.signals.approaches),
        "n_stop_signs": len(dplan.stops),
        "route_length_m": float(dplan.ego.length),
        "static_bbox_m": list(plan.bbox),
        "camera": camera.to_dict(),
        "ego_body": EGO_BODY,
        "camera_name": CAMERA_NAME,
        "vehicle_frame": "origin on the ground midway between the axles, x forward, y left, z up",
        "areas": list(AREAS[town]),
    }
    return Scene(spec, weather, meta, dplan, L)
