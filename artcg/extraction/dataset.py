"""Dataset: hair meshes -> generative inputs, and the dataset .npz file.

``extract`` runs the pipeline stages in order for every mesh: mesh (quads) ->
loops (pivotal strands) -> strands (repair, resample) -> selection (scalp
vector). Bad files are reported and skipped; the rest is still extracted.

Dataset file (.npz, no pickled objects; read with ``np.load(path)``):

=============== ================ =============================================
key             shape, dtype     meaning
=============== ================ =============================================
strands         (n, S, P, 3) f4  generative inputs, mesh units, Y up, root first
real            (n, S) bool      root got a real strand (else collapsed at root)
roots           (S, 3) f8        root grid on the scalp sphere
names           (n,) str         mesh name (``_mirror`` suffix for mirrored)
scalp_center    (3,) f8          scalp sphere centre, mesh units
scalp_radius    () f8            scalp sphere radius, mesh units
coverage        (n,) f8          fraction of roots given a real strand
config          () str           resolved config, JSON
reports         () str           per-mesh extraction reports, JSON list
=============== ================ =============================================
"""

from __future__ import annotations

import json
import os
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass

import numpy as np

from ..config import EXTRACTION_TABLES, config_json, load_config
from ..files import InputError, atomic_savez, read_npz
from ..geometry.augment import mirror_strands
from ..geometry.loops import HairFlow, LoopReport
from ..geometry.mesh import HairMesh, MeshError, load_mesh
from ..geometry.scalp import make_scalp, root_grid
from .selection import (continue_lines, hair_over, interpolate_guides, pass_over, select_strands,
                        streamlines_over)
from ..geometry.strands import RepairReport, polyline_length, repair, resample
from ..geometry.groom import GROOM_EXTENSIONS, read_curves
from .synth import KINDS, VERSION, write_set

MESH_EXTENSIONS = (".obj", ".glb", ".gltf", ".ply", ".stl", ".off")
INPUT_EXTENSIONS = MESH_EXTENSIONS + GROOM_EXTENSIONS  # hair-card meshes and strand grooms (curves)


@dataclass
class Dataset:
    """Generative inputs of a library of hair meshes (see the module docstring)."""

    strands: np.ndarray
    real: np.ndarray
    roots: np.ndarray
    names: np.ndarray
    scalp_center: np.ndarray
    scalp_radius: float
    coverage: np.ndarray
    config: dict
    reports: list

    def __len__(self):
        return len(self.names)


def mesh_inputs(inputs, head=None):
    """Expand files and folders into a sorted list of mesh files.

    The reference head is left out when it sits in a folder given as input
    (synthetic sets keep ``head.obj`` beside the hair).
    """
    head_real = os.path.realpath(head) if isinstance(head, (str, os.PathLike)) else None
    files = []
    for item in inputs:
        item = os.fspath(item)
        if os.path.isdir(item):
            found = sorted(os.path.join(item, f) for f in os.listdir(item)
                           if f.lower().endswith(INPUT_EXTENSIONS))
            files.extend(f for f in found if os.path.realpath(f) != head_real)
        else:
            files.append(item)  # a missing file is reported by extract, not here
    return files


def mesh_name(path):
    return os.path.splitext(os.path.basename(path))[0]


def style_names(files):
    """``{path: name}``: each file's stem, or, where stems collide (good.obj and good.glb, or one name
    in two folders), its file name, then its path: two styles never share a name."""
    names = {f: mesh_name(f) for f in files}
    for attempt in (os.path.basename, os.fspath):
        stems = [names[f] for f in files]
        for f in files:
            if stems.count(names[f]) > 1:
                names[f] = attempt(f)
    return names


def _generative_input(strands, cfg, scalp, roots, flow=None, mirrored=False, surface=None, given=None,
                      tubes=None):
    """Repaired strands -> ((S, P, 3) float, (S,) real, counts) for one mesh.

    ``given``: (strands (S, P, 3), taken (S,) bool), strands already on the grid (a groom's indexed guides,
    :func:`extract_curves`): the taken roots keep them as they are, and the steps below fill only the others.
    ``tubes``: ((len(strands),) bool, the strands that are lines of the flow's closed tubes; the tube lines
    repair left floating, off the head), for :func:`artcg.extraction.selection.continue_lines`.

    Each root takes, in this order: the streamline of the sheet over it (``flow``, a
    :class:`artcg.geometry.loops.HairFlow`; traced on the source and reflected when
    ``mirrored``; going on into a strand starting off the head where it ends, or into a tube's line
    where it passes over its start: :func:`artcg.extraction.selection.continue_lines`); a strand rooted
    within the selection vicinity (the selection
    operator); the rest of a strand passing over it; or, when the source
    ``surface`` ((N, 3) points) lies on the scalp over it (within
    ``repair.root_vicinity``), a strand interpolated from its neighbours. Roots
    with no hair over them stay collapsed.
    """
    r = scalp.radius
    s_cfg, sel = cfg["strands"], cfg["selection"]

    def resampled(polyline):
        return resample(polyline, s_cfg["points"], s_cfg["sampling"], s_cfg["curvature_weight"])

    if strands:
        flat = np.stack([resampled(s) for s in strands])
    else:
        flat = np.zeros((0, s_cfg["points"], 3))
    out = np.repeat(roots[:, None, :], s_cfg["points"], axis=1)
    real = np.zeros(len(roots), bool)
    counts = {"streamlines": 0, "selected": 0, "passed_over": 0, "interpolated": 0}
    if given is not None:
        out[given[1]], real[given[1]] = given[0][given[1]], True
    vicinity, height, min_length = sel["vicinity"] * r, sel["over_height"] * r, cfg["repair"]["min_length"] * r

    def take(found, what):
        for g, polyline in found.items():
            out[g], real[g] = resampled(polyline), True
        counts[what] += len(found)

    # the hair right over a root first: the streamline of the sheet there starts over
    # the root, wherever the sheet's own roots are; then strands rooted nearby
    if sel["pass_over"] and flow is not None:
        found = streamlines_over(flow, roots, real, scalp, vicinity, height, min_length, mirrored)
        attach = cfg["repair"]["attach_vicinity"] * r
        on_tube, floating = tubes if tubes is not None else (None, ())
        take(continue_lines(found, strands, attach, min_length, scalp, flow.turn, on_tube, floating), "streamlines")
    near, near_real = select_strands(flat, roots, scalp, sel["operator"], vicinity)
    fill = near_real & ~real
    out[fill], real[fill] = near[fill], True
    counts["selected"] = int(fill.sum())
    if sel["pass_over"]:
        take(pass_over(strands, roots, real, scalp, vicinity, height, min_length), "passed_over")
    if sel["interpolate"] and surface is not None:
        # gaps in hair lying on the scalp only: under hanging hair a child would be invented
        want = hair_over(roots, scalp, surface, sel["vicinity"] * r, cfg["repair"]["root_vicinity"] * r)
        out, real, filled = interpolate_guides(out, real, roots, scalp, want, 2 * sel["vicinity"] * r)
        counts["interpolated"] = int(len(filled))
    return out, real, counts


# what a hair-card mesh looks like, for the warnings of :func:`not_hair_warnings`: measured on the 8
# MakeHuman styles and 30 synthetic ones (quad share 1.00, isolated quads <= 31 %, afro01's single-quad
# cards; at least 52 % of strands rooted), against triangle and quad soups (quad share 0.01, 98 % isolated)
MIN_QUAD_SHARE, MAX_ISOLATED_QUADS, MIN_ROOTED_SHARE = 0.5, 0.75, 0.25


def not_hair_warnings(mesh, rooted, strands):
    """Why a mesh may not be hair cards, as messages (empty when it looks like hair).

    Parameters
    ----------
    mesh : HairMesh
    rooted, strands : int, strands kept after repair (rooted at the scalp), and found before it
    """
    said = []
    faces = len(mesh.quads) + len(mesh.triangles) + mesh.ngons
    if mesh.quad_share < MIN_QUAD_SHARE:
        said.append(f"only {len(mesh.quads)} of {faces} faces ({mesh.quad_share:.0%}) make quads: "
                    f"{len(mesh.triangles)} triangles could not be paired, {mesh.ngons} n-gons skipped")
    isolated = mesh.isolated_quads()
    if isolated > MAX_ISOLATED_QUADS * len(mesh.quads):
        said.append(f"{isolated} of {len(mesh.quads)} quads share no edge with another quad: hair cards are "
                    "strips of quads, this looks like a polygon soup")
    if strands and rooted < MIN_ROOTED_SHARE * strands:
        said.append(f"only {rooted} of {strands} strands start near the scalp: check --head and mesh.up")
    return said


def describe(report):
    """One line for a mesh's report (what ``data_tools/extract.py`` prints), with its warnings after it."""
    if "error" in report:
        return f"SKIPPED {report['error']}"
    skipped = []
    for key, what in (("triangles_skipped", "triangles"), ("ngons_skipped", "n-gons"),
                      ("closed_lines", "closed flow loops"), ("discarded_floating", "floating strands"),
                      ("dropped_short", "short strands")):
        if report.get(key):
            skipped.append(f"{report[key]} {what}")
    rec = f" ({report['quads_recovered']} recovered from triangles)" if report["quads_recovered"] else ""
    tubes = f", {report['tubes']} tubes" if report["tubes"] else ""
    source = f"{report['strands']} strands from {report['submeshes']} sub-meshes{tubes}, {report['quads']} quads{rec}"
    if report.get("kind") == "curves":
        source = (f"{report['curves']} curves ({report.get('indexed', 0)} guides at their grid roots, {report['strands']} "
                  "more rooted)")
    line = (f"{report['name']}: {source}, coverage {report['coverage']:.1%} (roots: {report['streamlines']} "
            f"streamlines, {report['selected']} rooted strands, {report['passed_over']} passing over, "
            f"{report['interpolated']} interpolated), {report['attached']} segments attached, "
            f"skipped: {', '.join(skipped) or 'nothing'}, {report['seconds']:.2f} s")
    return "\n".join([line] + [f"warning: {report['name']}: {w}" for w in report.get("warnings", [])])


def extract_curves(path, cfg, scalp, roots, mirror=False, name=None):
    """Extract one strand groom (``.abc``, ``.usd*``, ``.blend`` hair curves) into generative inputs.

    Curves are strands already: no mesh extraction and no joining of pieces.

    - A guide of artcg's own grooms (the file flags it and gives its root index on the grid:
      :func:`artcg.geometry.groom.read_curves` with ``guides=True``) with ``strands.points`` points whose
      root projects within ``selection.vicinity`` of that grid root is the generative input there, as it
      is: not resampled (resampling a sampled strand moves its points, as chords are shorter than arcs)
      and not left to root selection (which may hand a root a neighbour's curve). So a groom written from
      a dataset's strands (:func:`artcg.geometry.groom.write_usd` / ``write_abc``) gives them back exactly.
    - The other curves (children, other tools' grooms): the rooted ones (:func:`_rooted_curves`: within
      ``repair.root_vicinity``, at least ``repair.min_length``) go to root selection and resampling onto the
      roots left (:func:`_generative_input`, without a sheet's flow; their points are the hair surface that
      interpolation fills gaps under).

    A mirrored copy (``mirror``) takes every curve through selection (a guide's index names the root it was
    written at, not its mirror image).

    Returns
    -------
    list of (name, strands (S, P, 3) float32, real (S,) bool, report dict), as :func:`extract_mesh`; the
    report's ``indexed`` counts the roots taken from indexed guides

    Raises
    ------
    MeshError naming the file: unreadable, no curves, empty curves, NaN points, a one-point curve, an up
    axis that is neither Y nor Z, or no curve rooted at the scalp (saying when the curves would be
    rooted with the other up axis)
    """
    t0 = time.perf_counter()
    r = scalp.radius
    rp = cfg["repair"]
    try:
        lines, index = read_curves(path, cfg["mesh"]["up"], cfg["groom"]["meters_per_unit"], guides=True)
    except InputError as exc:
        raise MeshError(str(exc)) from None
    given, on_grid = _grid_guides(lines, index, scalp, roots, cfg["strands"]["points"],
                                  cfg["selection"]["vicinity"] * r)
    rest = [c for c, g in zip(lines, on_grid) if not g]
    fix = RepairReport()
    strands = _rooted_curves(rest, scalp, rp["root_vicinity"] * r, rp["min_length"] * r, fix) if rest else []
    if not strands and not given[1].any():
        raise MeshError(f"{path}: none of its {len(lines)} curves is rooted within repair.root_vicinity "
                        f"({rp['root_vicinity']} scalp radii) of the scalp; check --head, the scalp sphere "
                        f"and the up axis{_other_up_axis(lines, scalp, rp['root_vicinity'] * r)}.")
    starts = [s[0] for s in strands] + [g[0] for g in given[0][given[1]]]
    root_dist = scalp.distance(np.array(starts)) / r
    surface = np.concatenate(rest) if rest else None  # indexed guides are whole: nothing is filled under them
    name = name or mesh_name(path)
    versions = [(name, strands, False, surface, given)]
    if mirror:
        every = strands + [g for g in given[0][given[1]]]
        versions.append((name + "_mirror", mirror_strands(every, scalp.center), True,
                         mirror_strands([np.concatenate(lines)], scalp.center)[0], None))
    out = []
    for name, ss, mirrored, surf, grid in versions:
        gen, real, counts = _generative_input(ss, cfg, scalp, roots, None, mirrored, surf, grid)
        report = _report(name, path, ss, real, counts, root_dist, fix, LoopReport(), kind="curves",
                         curves=len(lines), indexed=int(grid[1].sum()) if grid is not None else 0,
                         quads=0, quads_recovered=0, degenerate_quads=0, warnings=[], triangles_skipped=0,
                         ngons_skipped=0)
        out.append((name, gen.astype(np.float32), real, report))
    for item in out:
        item[3]["seconds"] = (time.perf_counter() - t0) / len(out)
    return out


def _grid_guides(lines, index, scalp, roots, points, vicinity):
    """The curves that are guides on this root grid: ((strands (S, P, 3), taken (S,) bool), on_grid (C,) bool).

    A curve is taken at root ``index[c]`` when that is a root of the grid, the curve has ``points`` points
    and its first point projects onto the scalp within ``vicinity`` (mesh units) of the root (a groom
    written on another grid, or moved, is not taken on trust); the first such curve a root gets wins."""
    S = len(roots)
    grid = np.repeat(np.asarray(roots, np.float64)[:, None], points, axis=1)
    taken = np.zeros(S, bool)
    on_grid = np.zeros(len(lines), bool)
    for c in np.flatnonzero((index >= 0) & (index < S)):
        g, curve = int(index[c]), lines[c]
        if taken[g] or len(curve) != points:
            continue
        if np.linalg.norm(scalp.project(curve[:1])[0] - roots[g]) <= vicinity:
            grid[g], taken[g], on_grid[c] = curve, True, True
    return (grid, taken), on_grid


def _report(name, path, strands, real, counts, root_dist, fix, loops, **source):
    """One extraction report (see :func:`describe`): what the source was (``source``: a mesh's quads, a
    groom's curves), the repair and loop counts, how the roots got their strands, the coverage and how far
    the strands' roots sit from the scalp (radii)."""
    return {"name": name, "path": os.fspath(path), **source, **asdict(loops), **asdict(fix),
            "strands": len(strands), **counts, "coverage": float(real.mean()),
            "root_distance_radii": {"median": float(np.median(root_dist)), "p90": float(np.quantile(root_dist, 0.9)),
                                    "max": float(root_dist.max())}}


def _rooted_curves(lines, scalp, vicinity, min_length, report):
    """The curves rooted at the scalp, root first: a curve whose first point is within ``vicinity`` (mesh
    units), or, reversed, one whose last point only is; at least ``min_length`` long. A curve is a whole
    strand: unlike a mesh's flow lines nothing is attached to it (a groom's strands end near each other's
    tips all over, and joining them would make strands no artist drew)."""
    d0 = scalp.distance(np.array([c[0] for c in lines]))
    d1 = scalp.distance(np.array([c[-1] for c in lines]))
    flip = (d0 > vicinity) & (d1 <= vicinity)
    rooted = [c[::-1] if f else c for c, f, a in zip(lines, flip, (d0 <= vicinity) | flip) if a]
    report.reversed, report.rooted = int(flip.sum()), len(rooted)
    report.discarded_floating = len(lines) - len(rooted)
    out = [c for c in rooted if polyline_length(c) >= min_length]
    report.dropped_short = len(rooted) - len(out)
    return out


def _other_up_axis(lines, scalp, vicinity):
    """A hint when most curve roots would sit on the scalp had the file the other up axis (Y <-> Z, as
    mesh.up turns meshes, either way round), else ''."""
    d = np.array([s[0] for s in lines])
    turned = [np.stack([d[:, 0], -d[:, 2], d[:, 1]], 1), np.stack([d[:, 0], d[:, 2], -d[:, 1]], 1)]
    share = max(float((scalp.distance(t) <= vicinity).mean()) for t in turned)
    if share <= 0.5:
        return ""
    return (f"; {share:.0%} of its roots would be on the scalp with the other up axis: the file's up axis is "
            "wrong (USD: the stage's upAxis; Alembic: the config's mesh.up)")


def extract_mesh(path, cfg, scalp, roots, mirror=False, name=None):
    """Extract one mesh (and its mirror image) into generative inputs.

    ``name`` defaults to the file's stem (:func:`mesh_name`); the report's ``warnings`` say when the
    mesh does not look like hair cards (:func:`not_hair_warnings`).

    Returns
    -------
    list of (name, strands (S, P, 3) float32, real (S,) bool, report dict)

    Raises
    ------
    MeshError
        Unreadable file, or nothing rooted near the scalp.
    """
    t0 = time.perf_counter()
    mesh: HairMesh = load_mesh(path, cfg["mesh"]["up"])
    r = scalp.radius
    rp = cfg["repair"]
    loops = LoopReport()
    flow = HairFlow(mesh.vertices, mesh.quads, scalp)
    found = flow.pivotal_strands(loops)
    fix = RepairReport()
    floating = []
    strands = repair(found, scalp.distance, rp["root_vicinity"] * r, rp["attach_vicinity"] * r,
                     rp["min_length"] * r, fix, floating)
    # lines of closed tubes, kept or left floating: a plait's strands may start off the head under its cap
    on_tube = flow.on_tubes(strands)
    floating = [s for s, t in zip(floating, flow.on_tubes(floating)) if t]
    if not strands:
        why = "".join(f"; {w}" for w in not_hair_warnings(mesh, 0, 0))
        raise MeshError(f"{path}: no strand is rooted within repair.root_vicinity "
                        f"({rp['root_vicinity']} scalp radii) of the scalp; check --head, the scalp "
                        f"sphere and mesh.up ({cfg['mesh']['up']!r}){why}.")
    root_dist = scalp.distance(np.array([s[0] for s in strands])) / r
    surface = np.concatenate([mesh.vertices[np.unique(mesh.quads)], mesh.vertices[mesh.quads].mean(axis=1)])
    name = name or mesh_name(path)
    warnings = not_hair_warnings(mesh, len(strands), len(found))
    if name != mesh_name(path):
        warnings.append(f"another input is also named {mesh_name(path)!r}: this style is named {name!r}")
    versions = [(name, strands, False, surface, floating)]
    if mirror:
        versions.append((name + "_mirror", mirror_strands(strands, scalp.center), True,
                         mirror_strands([surface], scalp.center)[0], mirror_strands(floating, scalp.center)))
    out = []
    for name, ss, mirrored, surf, fl in versions:
        gen, real, counts = _generative_input(ss, cfg, scalp, roots, flow, mirrored, surf, tubes=(on_tube, fl))
        report = _report(name, path, ss, real, counts, root_dist, fix, loops,
                         quads=int(len(mesh.quads)), quads_recovered=int(mesh.recovered),
                         degenerate_quads=int(mesh.degenerate), warnings=list(warnings),
                         triangles_skipped=int(len(mesh.triangles)), ngons_skipped=int(mesh.ngons))
        out.append((name, gen.astype(np.float32), real, report))
    seconds = time.perf_counter() - t0
    for item in out:
        item[3]["seconds"] = seconds / len(out)
    return out


# worker state: set once per process, so only paths cross processes
_WORKER = {}
# the command-line tools' per-mesh time limit (seconds); a mesh still extracting then is skipped
TIME_LIMIT = 600.0
ORPHAN_WATCH = "artcg-orphan-watch"  # the watch thread's name: only worker processes have one


def _orphan_watch(parent, every=0.5):
    """In a worker process only: exit as soon as the parent process is gone (killed, not shut down), so
    no worker lingers re-parented to PID 1. Never started in the caller's process."""
    while True:
        time.sleep(every)
        if os.getppid() != parent:
            os._exit(1)


def _worker_state(cfg, head, mirror):
    scalp = make_scalp(cfg, head)
    _WORKER.update(cfg=cfg, scalp=scalp, roots=root_grid(scalp, cfg["roots"]), mirror=mirror)


def _worker_init(cfg, head, mirror):
    """Initialiser of a worker process: the orphan watch, then the shared extraction state."""
    threading.Thread(target=_orphan_watch, args=(os.getppid(),), name=ORPHAN_WATCH, daemon=True).start()
    _worker_state(cfg, head, mirror)


def _worker_run(path, name=None):
    w = _WORKER
    try:
        extract_one = extract_curves if os.fspath(path).lower().endswith(GROOM_EXTENSIONS) else extract_mesh
        return path, extract_one(path, w["cfg"], w["scalp"], w["roots"], w["mirror"], name), None
    except Exception as exc:  # one bad file must not stop the batch
        msg = str(exc) if isinstance(exc, MeshError) else f"{path}: {type(exc).__name__}: {exc}"
        return path, None, msg


def _limited_worker(conn, cfg, head, mirror, path, name):
    """One mesh in its own process, its result sent back on ``conn``; the caller may kill it."""
    threading.Thread(target=_orphan_watch, args=(os.getppid(),), name=ORPHAN_WATCH, daemon=True).start()
    if not _WORKER:  # a forked worker has the caller's state already; a spawned one builds it
        _worker_state(cfg, head, mirror)
    conn.send(_worker_run(path, name))
    conn.close()


def _run_time_limited(files, names, cfg, head, mirror, jobs, time_limit):
    """Extract each mesh in a worker process of its own, at most ``jobs`` at once, and kill the worker
    of a mesh still running after ``time_limit`` seconds (only a worker, never the caller).

    Yields (path, result, error) as meshes finish.
    """
    import multiprocessing as mp
    from multiprocessing.connection import wait

    ctx = mp.get_context()
    pending, running = list(files), {}
    try:
        while pending or running:
            while pending and len(running) < jobs:
                path = pending.pop(0)
                recv, send = ctx.Pipe(duplex=False)
                proc = ctx.Process(target=_limited_worker, args=(send, cfg, head, mirror, path, names[path]),
                                   daemon=True)
                proc.start()
                send.close()
                running[path] = (proc, recv, time.monotonic() + time_limit)
            soonest = min(deadline for _, _, deadline in running.values())
            wait([r for _, r, _ in running.values()] + [p.sentinel for p, _, _ in running.values()],
                 timeout=max(0.0, soonest - time.monotonic()))
            for path, (proc, recv, deadline) in list(running.items()):
                if recv.poll():
                    try:
                        result = recv.recv()
                    except EOFError:  # died while sending
                        result = (path, None, f"{path}: the extraction worker died (exit code {proc.exitcode})")
                    proc.join()
                elif not proc.is_alive():
                    proc.join()
                    result = (path, None, f"{path}: the extraction worker died (exit code {proc.exitcode}); "
                                          "the mesh may be too large for this machine's memory")
                elif time.monotonic() >= deadline:
                    proc.kill()
                    proc.join()
                    result = (path, None, f"{path}: extraction took longer than the time limit of "
                                          f"{time_limit:g} s and was stopped; skipped (raise the limit with "
                                          "--time-limit, or simplify the mesh)")
                else:
                    continue
                recv.close()
                del running[path]
                yield result
    finally:  # an error or an interrupt in the caller: no worker outlives the batch
        for proc, recv, _ in running.values():
            proc.kill()
            proc.join()
            recv.close()


def extract(inputs, config=None, head=None, mirror=None, jobs=1, progress=False, on_mesh=None, time_limit=None):
    """Extract a library of hair meshes into a :class:`Dataset`.

    Parameters
    ----------
    inputs : list of paths
        Mesh files or folders of them.
    config : dict or path, optional
        A resolved config (from :func:`artcg.config.load_config`) or a TOML path.
    head : path, optional
        Reference head mesh: the scalp sphere is fitted to it (unless the
        config gives one) and root distances are measured to its surface.
    mirror : bool, optional
        Add left-right mirrored copies; defaults to the config's augment.mirror.
    jobs : int
        Worker processes.
    progress : bool
        Show a progress bar (tqdm) over meshes.
    on_mesh : callable, optional
        Called as ``on_mesh(report_dict)`` for each extracted mesh and
        ``on_mesh({"path": ..., "error": message})`` for each skipped one.
    time_limit : float, optional
        Seconds one mesh may take (the command-line tools use :data:`TIME_LIMIT`). With a limit
        every mesh is extracted in a worker process, which is stopped when its mesh runs over; that
        mesh is reported as skipped, naming the file and the limit, and the rest is extracted.
        Without one (the default) meshes are extracted in this process when ``jobs`` is 1.

    Returns
    -------
    Dataset
        With ``reports`` holding one dict per extracted mesh and one
        ``{"path", "error"}`` per skipped file.

    Raises
    ------
    ValueError
        When no mesh could be extracted at all.
    """
    cfg = config if isinstance(config, dict) else load_config(config)
    mirror = cfg["augment"]["mirror"] if mirror is None else bool(mirror)
    files = _checked_inputs(inputs, head, time_limit)
    _worker_state(cfg, head, mirror)  # the scalp and roots here too; no orphan watch in the caller
    scalp, roots = _WORKER["scalp"], _WORKER["roots"]
    names = style_names(files)

    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(files), unit="mesh", desc="extract")
    results = _extract_files(files, names, cfg, head, mirror, jobs, time_limit, on_mesh, bar)
    if bar is not None:
        bar.close()
    return _assemble(files, results, cfg, scalp, roots)


def _checked_inputs(inputs, head, time_limit):
    """The mesh files of ``inputs`` (files or folders), else InputError when there are none or none
    exists; ValueError for a time limit that is not a positive number."""
    files = mesh_inputs(inputs, head)
    if not files:
        raise InputError(f"no mesh files found in {list(map(os.fspath, inputs))} "
                         f"(looked for {', '.join(INPUT_EXTENSIONS)})")
    missing = [f for f in files if not os.path.isfile(f)]
    if len(missing) == len(files):  # say so before asking for a head or a scalp sphere
        raise InputError(f"no such mesh file or folder: {', '.join(map(os.fspath, missing))}")
    if time_limit is not None and not time_limit > 0:
        raise ValueError(f"time_limit must be a positive number of seconds, got {time_limit!r}")
    return files


def _extract_files(files, names, cfg, head, mirror, jobs, time_limit, on_mesh, bar):
    """{path: (result, error)} of every file: with a time limit in a worker process each, else in a pool
    of ``jobs`` workers, else here. ``on_mesh`` and the progress bar hear of each mesh as it finishes."""
    results = {}
    if time_limit is not None:
        for path, res, err in _run_time_limited(files, names, cfg, head, mirror, max(1, jobs), time_limit):
            results[path] = (res, err)
            _notify(on_mesh, res, err, path, bar)
    elif jobs > 1 and len(files) > 1:
        with ProcessPoolExecutor(jobs, initializer=_worker_init, initargs=(cfg, head, mirror)) as pool:
            stream = pool.map(_worker_run, files, [names[f] for f in files])
            for path, res, err in stream:
                results[path] = (res, err)
                _notify(on_mesh, res, err, path, bar)
    else:
        for path in files:
            path, res, err = _worker_run(path, names[path])
            results[path] = (res, err)
            _notify(on_mesh, res, err, path, bar)
    return results


def _assemble(files, results, cfg, scalp, roots):
    """The :class:`Dataset` of the extracted meshes, in the order of ``files``, with a report for each
    (its error for a skipped one); InputError when none was extracted."""
    items, reports = [], []
    for path in files:
        res, err = results[path]
        if err is not None:
            reports.append({"path": path, "error": err})
        else:
            items.extend(res)
            reports.extend(r[3] for r in res)
    if not items:
        errors = "; ".join(r["error"] for r in reports)
        raise InputError(f"nothing could be extracted: {errors}")
    return Dataset(
        strands=np.stack([i[1] for i in items]),
        real=np.stack([i[2] for i in items]),
        roots=roots,
        names=np.array([i[0] for i in items]),
        scalp_center=scalp.center,
        scalp_radius=scalp.radius,
        coverage=np.array([i[2].mean() for i in items]),
        config=cfg,
        reports=reports,
    )


def _notify(on_mesh, res, err, path, bar):
    if on_mesh is not None:
        if err is not None:
            on_mesh({"path": path, "error": err})
        else:
            for item in res:
                on_mesh(item[3])
    if bar is not None:
        bar.update(1)


def synthetic_dataset(folder, count=30, seed=0, config=None, progress=False):
    """The embedded default data: a synthetic set from :mod:`artcg.extraction.synth`, extracted and cached.

    Meshes go to ``folder/synth<version>-<count>-s<seed>/``, the dataset to
    ``folder/synth<version>-<count>-s<seed>-<config hash>.npz``; both are reused when
    present (generation is deterministic per seed), so only the first call
    pays for them.

    Returns
    -------
    (Dataset, path of the cached .npz)
    """
    import hashlib


    cfg = config if isinstance(config, dict) else load_config(config)
    key = hashlib.sha1(json.dumps({k: cfg[k] for k in (*EXTRACTION_TABLES, "augment")},
                                 sort_keys=True).encode()).hexdigest()[:10]
    name = f"synth{VERSION}-{count}-s{seed}"
    path = os.path.join(folder, f"{name}-x{EXTRACTION_VERSION}-{key}.npz")
    if os.path.isfile(path):
        return load_dataset(path), path
    mesh_dir = os.path.join(folder, name)
    head = os.path.join(mesh_dir, "head.obj")
    if not os.path.isfile(head) or len(mesh_inputs([mesh_dir], head)) != count:
        write_set(mesh_dir, count, seed, kinds=KINDS)
    ds = extract([mesh_dir], cfg, head=head, progress=progress)
    save_dataset(path, ds)
    return ds, path


# bump when extraction changes the strands a mesh gives, so cached default data (synthetic_dataset) is
# rebuilt: 2 = quad re-matching around broken counts and streamlines spread beside repeated ones;
# 3 = closed edge loops count half when the flow family is chosen, strands rooted at a tip on the scalp;
# 4 = a closed tube gives its centre line and its inner and outer side lines; 5 = a tube's line that starts
# off the head goes on from a streamline passing over its start (a plait under its cap)
EXTRACTION_VERSION = 5


def save_dataset(path, ds: Dataset):
    """Write a dataset .npz atomically (temporary name, then rename)."""
    atomic_savez(
        path,
        strands=ds.strands.astype(np.float32), real=ds.real.astype(bool),
        roots=np.asarray(ds.roots, np.float64), names=np.asarray(ds.names, dtype=str),
        scalp_center=np.asarray(ds.scalp_center, np.float64),
        scalp_radius=np.float64(ds.scalp_radius), coverage=np.asarray(ds.coverage, np.float64),
        config=np.array(config_json(ds.config)), reports=np.array(json.dumps(ds.reports)),
    )


def load_dataset(path) -> Dataset:
    """Read a dataset .npz written by :func:`save_dataset` (no pickle).

    Every field is checked (:func:`_checked_dataset`); anything that is not a whole, valid dataset raises
    one :class:`~artcg.files.InputError` naming the file and the problem.
    """
    path = os.fspath(path)
    return _checked_dataset(path, read_npz(path, "dataset .npz", "make one with data_tools/extract.py"))


def _checked_dataset(path, z):
    """A :class:`Dataset` from the arrays of a dataset file, every field checked (InputError naming it)."""
    missing = [k for k in ("strands", "roots", "names", "scalp_center", "scalp_radius", "coverage", "config")
               if k not in z]
    if missing:
        raise InputError(f"{path}: not an artcg dataset, missing {', '.join(missing)}")

    def bad(what):
        return InputError(f"{path}: {what}; re-extract it with data_tools/extract.py")

    strands = z["strands"]
    if strands.ndim != 4 or strands.shape[-1] != 3 or strands.shape[0] < 1 or strands.shape[2] < 2:
        raise bad(f"strands must be (n >= 1, S, P >= 2, 3), got {strands.shape}")
    if strands.dtype.kind != "f":
        raise bad(f"strands must be real numbers, got dtype {strands.dtype}")
    if not np.isfinite(strands).all():
        styles = np.flatnonzero(~np.isfinite(strands).all(axis=(1, 2, 3))).tolist()
        raise bad(f"the strands of hairstyles {styles} contain NaN or infinite values")
    n, S = strands.shape[:2]
    roots, center = z["roots"], z["scalp_center"]
    if roots.shape != (S, 3) or roots.dtype.kind not in "fi" or not np.isfinite(roots).all():
        raise bad(f"roots must be ({S}, 3) finite numbers, got {roots.shape}")
    if center.shape != (3,) or center.dtype.kind not in "fi" or not np.isfinite(center).all():
        raise bad(f"scalp_center must be 3 finite numbers, got shape {center.shape}")
    try:
        radius = float(z["scalp_radius"])
    except (TypeError, ValueError):
        raise bad("scalp_radius must be a number") from None
    if not (np.isfinite(radius) and radius > 0):
        raise bad(f"scalp_radius must be a finite positive number, got {radius}")
    # hair lies within a few dozen scalp radii of the head: more is a unit or scaling error
    reach = float(np.abs(strands - center).max() / radius)
    if reach > 1000:
        raise bad(f"strands reach {reach:.3g} scalp radii from the scalp centre (expected < 1000)")
    names, coverage = z["names"], z["coverage"]
    if names.shape != (n,) or coverage.shape != (n,) or not np.isfinite(coverage).all():
        raise bad(f"names and coverage must have one entry per style ({n})")
    real = z.get("real", np.ones((n, S), bool))
    if real.shape != (n, S) or real.dtype != bool:
        raise bad(f"real must be ({n}, {S}) booleans")
    try:
        config = json.loads(str(z["config"]))
        reports = json.loads(str(z["reports"])) if "reports" in z else []
    except (ValueError, RecursionError):
        raise bad("config or reports is not valid JSON") from None
    if not isinstance(config, dict):
        raise bad("config must be a JSON object")
    return Dataset(strands=strands, real=real, roots=roots, names=names, scalp_center=center, scalp_radius=radius,
                   coverage=coverage, config=config, reports=reports)
