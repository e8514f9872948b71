"""Ray-traced planes with NVIDIA Sionna RT (the optional ``raytrace`` extra; docs/raytrace.md).

The scene is the city's mesh (:mod:`covpath.raytrace.mesh`) with ITU-R P.2040 materials as Sionna RT
ships them: terrain ``asphalt_concrete`` (valid 1-40 GHz), roofs ``concrete`` (1-100 GHz), walls
``brick`` (1-40 GHz). Every map cell is a transmitter at its antenna (grid ``(col, -row)``, altitude
ground + height AGL), vertically polarised, with covpath's pattern: isotropic (``omni``) or the sector
pattern of :mod:`covpath.antennas` (``sector3``: boresight at the sector's azimuth, the vertical cut
around its downtilt, ``G_max`` of the band), registered with Sionna as an antenna pattern. The UAV
receiver is isotropic and vertically polarised.

The planes (:mod:`covpath.raytrace.planes`) are one measurement surface: two triangles per cell,
following the terrain ``h`` m above it (corner altitude: the mean ground of the four pixels around the
corner, plus ``h``). Sionna's ``RadioMapSolver`` shoots ``rays`` rays per transmitter (Fibonacci
lattice), follows the line of sight and ``depth`` specular reflections (no diffuse scattering, no
refraction, no diffraction) and accumulates each cell's path gain: the incoherent mean over the cell's
area (no fast fading). One solver call takes at most :data:`MAX_RAYS_PER_SOLVE` rays: transmitters go in
batches. A cell's path gain is the mean of its two triangles. The mesh's line of sight of
each cell centre to each transmitter is an exact ray-mesh test (Mitsuba ``ray_test``).

Sionna's LLVM backend (the CPU) needs libLLVM >= 19: ``DRJIT_LIBLLVM_PATH``, else Debian's
``libllvm19`` at its usual place; :func:`llvm_library` finds it. A GPU (CUDA) is used where Dr.Jit finds
one and ``COVPATH_RT_VARIANT`` says ``cuda_ad_mono_polarized``.
"""

from __future__ import annotations

import glob
import os
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from covpath.antennas import AntennaModel
from covpath.bands import BandConfig
from covpath.city import City
from covpath.errors import InputTooLarge, InvalidInput, Unavailable
from covpath.raytrace.mesh import CityMesh, city_mesh
from covpath.raytrace.planes import MAX_VALUES, PlaneGrid, RaytracedPlanes, RaytraceSettings, cell_tx_dbm
from covpath.volume import MapSpec, cells_of

MATERIALS = {"terrain": "asphalt_concrete", "roof": "concrete", "wall": "brick"}
"""ITU-R P.2040 material of each mesh part (Sionna RT's ``ITURadioMaterial`` types; the frequency range of
each comes from Sionna's own table)."""
MAX_RAYS_PER_SOLVE = 2**31
"""Rays of one solver call (all its transmitters together): Dr.Jit arrays hold fewer than 2^32 entries,
so larger solves go in batches of transmitters."""
LLVM_PLACES = ("/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1", "/usr/lib/x86_64-linux-gnu/libLLVM-19.so",
               "/usr/lib/llvm-19/lib/libLLVM.so.19.1", "/usr/lib/aarch64-linux-gnu/libLLVM.so.19.1")
VARIANT = "llvm_ad_mono_polarized"


def llvm_library() -> str | None:
    """The libLLVM (>= 19) Dr.Jit's CPU backend will load: ``DRJIT_LIBLLVM_PATH`` or a known place."""
    env = os.environ.get("DRJIT_LIBLLVM_PATH")
    if env:
        return env if os.path.exists(env) else None
    for p in LLVM_PLACES + tuple(sorted(glob.glob("/usr/lib/llvm-2*/lib/libLLVM.so.*"))):
        if os.path.exists(p):
            return p
    return None


def _sionna() -> tuple[Any, Any, Any]:
    """Import Mitsuba, Dr.Jit and Sionna RT on the right backend, or raise :class:`Unavailable`."""
    variant = os.environ.get("COVPATH_RT_VARIANT", VARIANT)
    if variant.startswith("llvm"):
        lib = llvm_library()
        if lib is None:
            raise Unavailable("Sionna RT's CPU backend needs libLLVM >= 19: install Debian's libllvm19 "
                              "(apt-get install libllvm19) or set DRJIT_LIBLLVM_PATH", "raytrace")
        os.environ["DRJIT_LIBLLVM_PATH"] = lib
    try:
        import drjit as dr
        import mitsuba as mi
    except ImportError as e:
        raise Unavailable(f"the ray tracer is not installed ({e}): pip install 'covpath[raytrace]'",
                          "raytrace") from e
    try:
        mi.set_variant(variant)
        import sionna.rt as rt
    except (ImportError, AttributeError, RuntimeError) as e:
        raise Unavailable(f"Sionna RT cannot start on {variant}: {e}", "raytrace") from e
    return mi, dr, rt


def versions() -> dict[str, str]:
    """Versions of the ray tracer's parts (stored with every solve)."""
    from importlib.metadata import version

    return {p: version(p) for p in ("sionna-rt", "mitsuba", "drjit")}


def _mi_mesh(mi: Any, name: str, verts: np.ndarray, faces: np.ndarray) -> Any:  # noqa: ANN401
    mesh = mi.Mesh(name, len(verts), len(faces))
    params = mi.traverse(mesh)
    params["vertex_positions"] = mi.Float(np.ascontiguousarray(verts, np.float32).ravel())
    params["faces"] = mi.UInt32(np.ascontiguousarray(faces, np.uint32).ravel())
    params.update()
    return mesh


def measurement_surface(city: City, grid: PlaneGrid,
                        heights: tuple[float, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and faces of the planes: per height ``2 ny nx`` triangles, triangle ``t`` and ``t + ny
    nx`` (within the height's block) the two halves of cell ``t`` (row-major)."""
    c = grid.cell_m
    rows = grid.row0 + c * np.arange(grid.ny + 1)  # corner between pixel rows r - 1 and r
    cols = grid.col0 + c * np.arange(grid.nx + 1)
    g = city.ground.astype(np.float64)
    ny_, nx_ = g.shape

    def gnd(r: np.ndarray, cc: np.ndarray) -> np.ndarray:
        return g[np.clip(r, 0, ny_ - 1), np.clip(cc, 0, nx_ - 1)]

    rr, cc = np.meshgrid(rows, cols, indexing="ij")
    corner = (gnd(rr - 1, cc - 1) + gnd(rr - 1, cc) + gnd(rr, cc - 1) + gnd(rr, cc)) / 4.0
    n_v = rr.size
    i = (np.arange(grid.ny)[:, None] * (grid.nx + 1) + np.arange(grid.nx)[None, :]).ravel()
    w = grid.nx + 1
    tri = np.concatenate((np.stack((i, i + w, i + w + 1), 1), np.stack((i, i + w + 1, i + 1), 1)))
    verts, faces = [], []
    for k, h in enumerate(heights):
        verts.append(np.stack((cc - 0.5, -(rr - 0.5), corner + h), -1).reshape(-1, 3))
        faces.append(tri + k * n_v)
    return np.concatenate(verts), np.concatenate(faces).astype(np.int32)


def _sector_pattern(rt: Any, dr: Any, mi: Any, ant: AntennaModel, g_max_dbi: float, tilt_deg: float) -> str:
    """Register covpath's sector pattern (:mod:`covpath.antennas`) for one downtilt; returns its name.

    In the transmitter's frame (boresight +x, turned to the sector's azimuth), Sionna gives the zenith
    angle ``theta`` and azimuth ``phi``: the angle below the horizontal is ``theta - 90 deg``."""
    name = f"covpath_sector_{ant.phi3db_deg:g}_{ant.a_m_db:g}_{ant.theta3db_deg:g}_{ant.sla_v_db:g}_" \
           f"{g_max_dbi:g}_{tilt_deg:g}"
    deg = np.pi / 180.0

    def v_pattern(theta: Any, phi: Any) -> Any:  # noqa: ANN401 - mi.Float -> mi.Complex2f
        ph = phi + dr.pi
        ph -= dr.floor(ph / (2.0 * dr.pi)) * 2.0 * dr.pi
        ph -= dr.pi
        a_h = -dr.minimum(12.0 * (ph / (ant.phi3db_deg * deg)) ** 2, ant.a_m_db)
        below = theta - dr.pi / 2.0
        a_v = -dr.minimum(12.0 * ((below - tilt_deg * deg) / (ant.theta3db_deg * deg)) ** 2, ant.sla_v_db)
        a_db = g_max_dbi - dr.minimum(-(a_h + a_v), ant.a_m_db)
        return mi.Complex2f(dr.sqrt(dr.power(10.0, a_db / 10.0)), 0)

    def factory(*, polarization: str, polarization_model: str = "tr38901_2") -> Any:  # noqa: ANN401
        return rt.PolarizedAntennaPattern(v_pattern=v_pattern, polarization=polarization,
                                          polarization_model=polarization_model)

    rt.register_antenna_pattern(name, factory)
    return name


ANTENNA_CLEARANCE_M = 0.5
"""Least height of an antenna above the mesh roof of the pixel it stands on."""


def _check_antennas(city: City, mesh: CityMesh) -> None:
    """Refuse a site whose antenna is not above the mesh's (flat, region-mean) roof at its pixel: the ray
    tracer would start inside the building."""
    rows, cols = mesh.roof_height.shape
    for site, (c, r, z) in zip(city.meta.sites, city.site_grid(), strict=True):
        roof = mesh.roof_height[int(np.clip(round(r), 0, rows - 1)), int(np.clip(round(c), 0, cols - 1))]
        if np.isfinite(roof) and z < roof + ANTENNA_CLEARANCE_M:
            raise InvalidInput(f"site {site.id!r}: its antenna ({z:.1f} m) is not {ANTENNA_CLEARANCE_M:g} m "
                               f"above the mesh roof of its building ({roof:.1f} m), so the ray tracer would "
                               "start inside it", "city")


def _check_materials(band: BandConfig) -> None:
    """Refuse a band outside the range in which Sionna RT defines every material of :data:`MATERIALS`."""
    from sionna.rt.radio_materials.itu import ITU_MATERIALS_PROPERTIES

    for part, name in MATERIALS.items():
        if not any(lo <= band.fc_ghz <= hi for lo, hi in ITU_MATERIALS_PROPERTIES[name]):
            ranges = ", ".join(f"{lo:g}-{hi:g} GHz" for lo, hi in ITU_MATERIALS_PROPERTIES[name])
            raise InvalidInput(f"{band.fc_ghz:g} GHz is outside the range of the {part} material {name!r} "
                               f"({ranges})", "band")


def _scene(mi: Any, rt: Any, mesh: CityMesh, band: BandConfig) -> Any:  # noqa: ANN401
    scene = rt.load_scene()
    objs = [rt.SceneObject(mi_mesh=_mi_mesh(mi, f"mesh-{part}", mesh.vertices[part], mesh.faces[part]),
                           name=f"city-{part}",
                           radio_material=rt.ITURadioMaterial(f"itu-{part}", MATERIALS[part], thickness=0.2))
            for part in MATERIALS if len(mesh.faces[part])]
    scene.edit(add=objs)
    scene.frequency = band.fc_ghz * 1e9
    scene.rx_array = rt.PlanarArray(num_rows=1, num_cols=1, pattern="iso", polarization="V")
    return scene


def _mesh_los(mi: Any, scene: Any, points: np.ndarray, tx: np.ndarray) -> np.ndarray:  # noqa: ANN401
    """``(K, n)``: the segment from each point to each transmitter misses the mesh."""
    out = np.empty((len(tx), len(points)), bool)
    o = mi.Point3f(*[mi.Float(points[:, i].astype(np.float32)) for i in range(3)])
    for k, t in enumerate(tx):
        d = t[None, :] - points
        dist = np.linalg.norm(d, axis=1)
        u = d / dist[:, None]
        ray = mi.Ray3f(o, mi.Vector3f(*[mi.Float(u[:, i].astype(np.float32)) for i in range(3)]))
        ray.maxt = mi.Float((dist * (1.0 - 1e-4)).astype(np.float32))
        out[k] = ~np.asarray(scene.mi_scene.ray_test(ray), dtype=bool)
    return out


def raytrace(
    city: City, spec: MapSpec, band_id: str, settings: RaytraceSettings,
    progress: Callable[[str], None] | None = None,
) -> RaytracedPlanes:
    """Ray-trace ``settings.heights`` over ``spec``'s area for one band of the map (module docstring)."""
    try:
        band = spec.band(band_id)
    except KeyError:
        raise InvalidInput(f"the map has no band {band_id!r}; it has {[b.id for b in spec.bands]}",
                           "band") from None
    top = max(settings.heights)
    if top > spec.top_agl:
        raise InvalidInput(f"{top:g} m is above the map's top ({spec.top_agl:g} m above ground)", "heights")
    grid = PlaneGrid.of_map(spec, settings.cell_m)
    cells = cells_of(city, spec.antenna)
    n_values = len(settings.heights) * len(cells.site) * grid.ny * grid.nx
    if n_values > MAX_VALUES:
        raise InputTooLarge(f"{len(settings.heights)} heights x {len(cells.site)} cells x {grid.ny} x "
                            f"{grid.nx} plane cells = {n_values:.3g} path gains; the limit is "
                            f"{MAX_VALUES:.3g}: larger cells or fewer heights", "cell_m")
    say = progress or (lambda _msg: None)
    t0 = time.perf_counter()
    mesh = city_mesh(city, min_height_m=settings.min_height_m, step_m=settings.step_m,
                     terrain_cell_m=settings.terrain_cell_m)
    _check_antennas(city, mesh)
    t_mesh = time.perf_counter() - t0
    mi, dr, rt = _sionna()
    _check_materials(band)
    scene = _scene(mi, rt, mesh, band)
    say(f"mesh: {mesh.n_triangles} triangles ({t_mesh:.1f} s)")
    verts, faces = measurement_surface(city, grid, settings.heights)
    surface = _mi_mesh(mi, "planes", verts, faces)
    sites = city.site_grid()
    tx_dbm = cell_tx_dbm(city, spec, band)
    pos = np.stack((sites[cells.site, 0], -sites[cells.site, 1], sites[cells.site, 2]), axis=1)
    n_h, n_c = len(settings.heights), grid.ny * grid.nx
    gain = np.zeros((n_h, len(cells.site), grid.ny, grid.nx), np.float32)
    groups = sorted(set(cells.tilt.tolist())) if spec.antenna.kind == "sector3" else [None]
    solver = rt.RadioMapSolver()
    t1 = time.perf_counter()
    for tilt in groups:
        ks = np.flatnonzero(cells.tilt == tilt) if tilt is not None else np.arange(len(cells.site))
        ks = ks[np.isfinite(tx_dbm[ks])]
        if not len(ks):
            continue
        pattern = "iso" if tilt is None else _sector_pattern(rt, dr, mi, spec.antenna, band.g_max_dbi, tilt)
        scene.tx_array = rt.PlanarArray(num_rows=1, num_cols=1, pattern=pattern, polarization="V")
        per = max(1, MAX_RAYS_PER_SOLVE // settings.rays)
        for b0 in range(0, len(ks), per):
            batch = ks[b0 : b0 + per]
            for name in list(scene.transmitters):
                scene.remove(name)
            for k in batch:
                yaw = np.radians(90.0 - cells.azimuth[k]) if tilt is not None else 0.0
                scene.add(rt.Transmitter(f"cell{k}", position=mi.Point3f(*pos[k].tolist()),
                                         orientation=mi.Point3f(float(yaw), 0.0, 0.0),
                                         power_dbm=float(tx_dbm[k])))
            rm = solver(scene, measurement_surface=surface, samples_per_tx=settings.rays,
                        max_depth=settings.depth, los=True, specular_reflection=settings.depth > 0,
                        diffuse_reflection=False, refraction=False, seed=settings.seed)
            pg = np.asarray(rm.path_gain.numpy(), np.float32).reshape(len(batch), n_h, 2, n_c)
            half = pg[:, :, 0]
            half += pg[:, :, 1]
            half *= np.float32(0.5)
            gain[:, batch] = half.reshape(len(batch), n_h, grid.ny, grid.nx).transpose(1, 0, 2, 3)
            del rm, pg, half
            say(f"solved {b0 + len(batch)} of {len(ks)} transmitter(s), {settings.rays:.3g} rays each "
                f"({time.perf_counter() - t1:.1f} s)")
    t_solve = time.perf_counter() - t1
    rc, cc = grid.centres()
    los = np.empty((n_h, len(cells.site), grid.ny, grid.nx), bool)
    g = city.ground[rc, cc].astype(np.float64).ravel()
    for h, hh in enumerate(settings.heights):
        pts = np.stack((cc.ravel().astype(np.float64), -rc.ravel().astype(np.float64), g + hh), axis=1)
        los[h] = _mesh_los(mi, scene, pts, pos).reshape(len(cells.site), grid.ny, grid.nx)
    info = {"versions": versions(), "variant": mi.variant(), "triangles": int(mesh.n_triangles),
            "materials": MATERIALS, "mesh_s": round(t_mesh, 2), "solve_s": round(t_solve, 2),
            "total_s": round(time.perf_counter() - t0, 2)}
    return RaytracedPlanes(band=band, settings=settings, grid=grid, cell_ids=cells.ids, tx_dbm=tx_dbm,
                           path_gain=gain, los=los, valid=grid.valid(city, settings.heights), info=info)
