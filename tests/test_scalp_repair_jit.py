"""The compiled scalp repair against the sphere (artcg.geometry.scalp_repair_jit) repairs strands as the
numpy path does (the reference, and what the Blender add-on runs): the same points to rounding, the
same cut segments, shortened strands, counts and report.

The strands reach every step: walks from roots on the surface, chords across the sphere, strands lying
deep inside, strands hanging along the surface and dipping in, and nearly symmetric chords through the
centre, whose lifts balance so that the passes go on to the radial ones (NEAREST_PASSES and beyond);
with fewer SEGMENT_PASSES (set on scalp_repair, which the kernel reads on every call) many strands end
at the last resort, shortened. The sphere is far from the origin, as a head in centimetres is.
"""

import numpy as np
import pytest

pytest.importorskip("numba", reason="numba is not installed (pip install -e '.[fast]'): the compiled repair "
                                    "is not built and the numpy path is the only one")

import artcg.geometry.scalp_repair as repair  # noqa: E402
from artcg.geometry import jit  # noqa: E402
from artcg.geometry.scalp import Scalp  # noqa: E402
from artcg.geometry.scalp_repair import push_outside  # noqa: E402

CENTER = np.array([3.0, 150.0, -2.0])
RADIUS = 9.0
TOL = 1e-9 * RADIUS
MARGIN = 0.02


@pytest.fixture(autouse=True)
def _both_paths(monkeypatch):
    """Each test sets ARTCG_NO_JIT itself: an ARTCG_NO_JIT=1 run of the suite compares the two paths too."""
    monkeypatch.delenv("ARTCG_NO_JIT", raising=False)


def unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def dipping_strands(rng, P, count=300):
    """(count, P, 3) strands of five kinds, most of them with points or segments inside the sphere."""
    C, R = CENTER, RADIUS
    kind = rng.integers(0, 5, count)[:, None, None]
    u = unit(rng.normal(size=(count, 3)))
    roots = C + R * u
    t = np.linspace(0.0, 1.0, P)[:, None]
    steps = rng.normal(size=(count, P - 1, 3)) * R * rng.uniform(0.05, 0.5, (count, 1, 1))
    walk = np.concatenate([roots[:, None], roots[:, None] + np.cumsum(steps, 1)], 1)
    far = C + R * rng.uniform(0.9, 1.3, (count, 1)) * unit(rng.normal(size=(count, 3)))
    chord = roots[:, None] + t[None] * (far - roots)[:, None]
    deep = C + R * rng.uniform(0.0, 0.9, (count, 1, 1)) * unit(rng.normal(size=(count, P, 3)))
    deep[:, 0] = roots
    radii = rng.uniform(0.7, 1.1, (count, P, 1))
    radii[:, 0] = 1.0
    hang = C + R * radii * unit(u[:, None] + np.cumsum(rng.normal(size=(count, P, 3)) * 0.2, 1))
    # a chord from the root to near its antipode, then straight out: the samples on either side of the
    # centre lift either way, so the chord moves by little per pass (nearer symmetric, more passes)
    tip = 2 * C - roots + rng.normal(size=(count, 3)) * R * rng.choice([1e-4, 1e-3, 1e-2], (count, 1))
    onward = tip[:, None] - 0.3 * R * np.arange(P - 1)[None, :, None] * u[:, None]
    symmetric = np.concatenate([roots[:, None], onward], 1)
    return np.where(kind == 0, walk, np.where(kind == 1, chord, np.where(kind == 2, deep,
                                                                          np.where(kind == 3, hang, symmetric))))


def planes(x):
    return np.array(np.transpose(x, (2, 1, 0)), order="C")


def compiled():
    module = jit.compiled("scalp_repair_jit")
    assert module is not None
    return module


def both_push(monkeypatch, strands, **kw):
    """push_outside with the numpy path (ARTCG_NO_JIT) and compiled: ((numpy strands, report), (compiled ...))."""
    monkeypatch.setenv("ARTCG_NO_JIT", "1")
    assert jit.compiled("scalp_repair_jit") is None
    reference = push_outside(strands, Scalp(CENTER, RADIUS), **kw)
    monkeypatch.delenv("ARTCG_NO_JIT")
    assert jit.compiled("scalp_repair_jit") is not None
    return reference, push_outside(strands, Scalp(CENTER, RADIUS), **kw)


def assert_outside(strands, report):
    """No point and no segment sample of repaired strands (..., P, 3) inside the sphere."""
    x = np.asarray(strands).reshape(-1, strands.shape[-2], 3)
    assert np.linalg.norm(x - CENTER, axis=-1).min() >= RADIUS * (1 - 1e-9)
    samples, _ = repair._segment_samples(x)
    assert np.linalg.norm(samples - CENTER, axis=-1).min() >= RADIUS * (1 - 1e-9)
    assert report["inside_after"] == 0.0 and report["segments_inside_after"] == 0.0


@pytest.mark.parametrize("P", [2, 3, 10, 20])
def test_the_kernel_repairs_as_numpy_does(monkeypatch, P):
    rng = np.random.default_rng(P)
    x = dipping_strands(rng, P)
    m = MARGIN * RADIUS
    radial = []  # the numpy path's radial passes (n_pass >= NEAREST_PASSES): the data must need them
    exit_ = repair._radial_exit
    monkeypatch.setattr(repair, "_radial_exit", lambda q, scalp, *a: radial.append(len(q)) or exit_(q, scalp, *a))
    Y, cut, shortened, inside = repair._repair(planes(x), Scalp(CENTER, RADIUS), m, 3)
    assert radial, "no strand reached the radial lifts: the test data does not exercise them"
    Yj, cutj, shortenedj, insidej = compiled().repair_sphere(planes(x), CENTER, RADIUS, m, 3)
    assert np.abs(Yj - Y).max() <= TOL
    assert inside == insidej and inside > P * 30  # many points were inside
    np.testing.assert_array_equal(cutj, cut)
    np.testing.assert_array_equal(shortenedj, shortened)
    moved = np.abs(Y - planes(x)).max((0, 1)) > 0
    assert moved.sum() > 100  # most strands were repaired ...
    assert (~moved).sum() > 0  # ... not all
    # push_outside on the strands' own segments: the same strands and the same report, and nothing inside
    (fixed, report), (fixedj, reportj) = both_push(monkeypatch, x, margin=MARGIN, smooth=3, refine=1)
    assert np.abs(fixedj - fixed).max() <= TOL
    assert reportj == report and report["inside_before"] > 0
    assert_outside(fixedj, reportj)
    np.testing.assert_array_equal(fixedj[:, 0], x[:, 0])  # roots on the surface stay
    np.testing.assert_array_equal(fixedj[~moved], x[~moved])
    # and on the finer curve (the default): the same on both paths, every point outside
    (fixed, report), (fixedj, reportj) = both_push(monkeypatch, x, margin=MARGIN, smooth=3)
    assert np.abs(fixedj - fixed).max() <= TOL and reportj == report
    assert np.linalg.norm(fixedj - CENTER, axis=-1).min() >= RADIUS * (1 - 1e-9)
    assert report["inside_after"] == 0.0 and report["segments_inside_after"] == 0.0
    np.testing.assert_array_equal(fixedj[:, 0], x[:, 0])


@pytest.mark.parametrize("passes", [0, 1, repair.NEAREST_PASSES + 1])
def test_the_last_resort_shortens_the_same_strands(monkeypatch, passes):
    """With few SEGMENT_PASSES (read on every call by both paths) strands still cutting through end early:
    the same strands, at the same segment, and after NEAREST_PASSES passes the radial lifts agree too."""
    monkeypatch.setattr(repair, "SEGMENT_PASSES", passes)
    radial = []
    exit_ = repair._radial_exit
    monkeypatch.setattr(repair, "_radial_exit", lambda q, scalp, *a: radial.append(len(q)) or exit_(q, scalp, *a))
    m = MARGIN * RADIUS
    total = 0
    for P in (2, 3, 10, 20):
        x = dipping_strands(np.random.default_rng(100 + P), P)
        Y, cut, shortened, inside = repair._repair(planes(x), Scalp(CENTER, RADIUS), m, 3)
        assert bool(radial) == (passes > repair.NEAREST_PASSES)
        Yj, cutj, shortenedj, insidej = compiled().repair_sphere(planes(x), CENTER, RADIUS, m, 3)
        assert np.abs(Yj - Y).max() <= TOL and inside == insidej
        np.testing.assert_array_equal(shortenedj, shortened)
        np.testing.assert_array_equal(cutj, cut)
        total += shortened.sum()
        # a shortened strand ends at one point: the start of its first cut segment
        ends = Yj[:, -1, shortenedj]
        assert (np.abs(Yj[:, -2, shortenedj] - ends) == 0).all()
        (fixed, report), (fixedj, reportj) = both_push(monkeypatch, x, margin=MARGIN, smooth=3, refine=1)
        assert np.abs(fixedj - fixed).max() <= TOL and reportj == report
        assert report["strands_shortened"] > 0
        assert_outside(fixedj, reportj)
    assert total >= 10


def test_a_batch_is_repaired_as_its_strands(monkeypatch):
    rng = np.random.default_rng(7)
    x = dipping_strands(rng, 10, count=240).reshape(2, 120, 10, 3)
    (fixed, report), (fixedj, reportj) = both_push(monkeypatch, x, margin=MARGIN, smooth=2, refine=1)
    assert fixedj.shape == x.shape and np.abs(fixedj - fixed).max() <= TOL and reportj == report
    assert_outside(fixedj, reportj)
    one, _ = push_outside(x[1], Scalp(CENTER, RADIUS), margin=MARGIN, smooth=2, refine=1)
    np.testing.assert_array_equal(fixedj[1], one)  # strand by strand: the batch changes nothing
    # float32 input, as a decoder gives: the same float64 repair
    (f32, r32), (f32j, r32j) = both_push(monkeypatch, x.astype(np.float32), margin=MARGIN, smooth=2)
    assert f32j.dtype == np.float64 and np.abs(f32j - f32).max() <= TOL and r32j == r32


def test_strands_already_clear_are_left_exactly_as_they_are(monkeypatch):
    """Outside strands, also those the quick bound cannot clear (straight out from a root on the surface,
    long segments close to it), come out bitwise unchanged on both paths."""
    rng = np.random.default_rng(11)
    u = unit(rng.normal(size=(200, 3)))
    side = unit(np.cross(u, rng.normal(size=(200, 3))))
    t = np.linspace(0.0, 1.0, 10)[None, :, None]
    out = CENTER + RADIUS * (u[:, None] * (1.0 + 0.5 * t))                      # straight out of the surface
    above = CENTER + RADIUS * unit(u[:, None] + 0.15 * t * side[:, None]) * 1.02  # along it, 2% above
    chords = CENTER + RADIUS * 1.02 * ((1 - t) * u[:, None] + t * unit(u + 0.2 * side)[:, None])
    x = np.concatenate([out, above, chords])
    assert not repair._clear_of_sphere(planes(x), Scalp(CENTER, RADIUS)).all()  # some go through the repair
    for strands in (x, x[:, :2], x[:, :3]):
        (fixed, report), (fixedj, reportj) = both_push(monkeypatch, strands, margin=MARGIN, smooth=3)
        np.testing.assert_array_equal(fixed, strands)
        np.testing.assert_array_equal(fixedj, strands)
        assert reportj == report == {"inside_before": 0.0, "inside_after": 0.0, "segments_inside_after": 0.0,
                                     "strands_shortened": 0.0}
    Yj, cutj, shortenedj, insidej = compiled().repair_sphere(planes(x), CENTER, RADIUS, MARGIN * RADIUS, 3)
    np.testing.assert_array_equal(Yj, planes(x))
    assert insidej == 0 and not cutj.any() and not shortenedj.any()


def test_single_points_and_the_switch(monkeypatch):
    """P = 1 (no segments: every strand is raised), and ARTCG_NO_JIT turns the kernel off."""
    rng = np.random.default_rng(5)
    x = CENTER + RADIUS * rng.uniform(0.2, 1.5, (50, 1, 1)) * unit(rng.normal(size=(50, 1, 3)))
    (fixed, report), (fixedj, reportj) = both_push(monkeypatch, x, margin=MARGIN, smooth=3)
    assert np.abs(fixedj - fixed).max() <= TOL and reportj == report and report["inside_before"] > 0
    monkeypatch.setenv("ARTCG_NO_JIT", "1")
    assert jit.compiled("scalp_repair_jit") is None


def test_non_finite_points_spread_as_in_numpy(monkeypatch):
    """A NaN or infinite point (a broken decode) spoils the same points on both paths, and only its strand."""
    rng = np.random.default_rng(9)
    x = dipping_strands(rng, 10, count=60)
    x[3, 4, 1] = np.nan
    x[7, 0, 0] = np.inf
    x[11, 2, 2] = -np.inf
    x[13, 5] = CENTER  # a point at the centre has no outward direction: it stays until a lift moves it
    with np.errstate(invalid="ignore", over="ignore"):
        (fixed, report), (fixedj, reportj) = both_push(monkeypatch, x, margin=MARGIN, smooth=3)
    np.testing.assert_array_equal(np.isnan(fixedj), np.isnan(fixed))
    np.testing.assert_array_equal(np.isfinite(fixedj), np.isfinite(fixed))
    finite = np.isfinite(fixed)
    assert np.abs(fixedj[finite] - fixed[finite]).max() <= TOL and reportj == report
    assert set(np.flatnonzero(~finite.all((1, 2)))) <= {3, 7, 11}
