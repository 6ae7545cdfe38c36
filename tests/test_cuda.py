"""The CUDA backend against the CPU one (docs/model.md section 4).

Without a GPU these tests run Numba's CUDA simulator (``NUMBA_ENABLE_CUDASIM=1``,
set here unless the environment says otherwise), which executes the same
kernels in Python, slowly: sizes stay at a few hundred nodes. On a machine
with a GPU, ``NUMBA_ENABLE_CUDASIM=0 pytest tests/test_cuda.py`` runs them
on the device (``benchmarks/gpu.sh`` does), and the ``gpu``-marked tests,
which need a real device, run too. Everything here skips when numba-cuda is
not installed, except the error paths of an absent backend.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from capswim import ConfigError, icosphere, load_config
from capswim.config import SCHEMA
from capswim.config import check_backend
from capswim.kernels import make_far_field, stokeslet_sum
from capswim.kernels import cpu

os.environ.setdefault("NUMBA_ENABLE_CUDASIM", "1")
SIMULATOR = os.environ["NUMBA_ENABLE_CUDASIM"] not in ("", "0")
ROOT = Path(__file__).resolve().parents[1]

try:
    import numba_cuda  # noqa: F401
    HAVE_NUMBA_CUDA = True
except ImportError:
    HAVE_NUMBA_CUDA = False


def _reason():
    if not HAVE_NUMBA_CUDA:
        return 'numba-cuda is not installed (pip install -e ".[cuda]")'
    from capswim.kernels import cuda

    return cuda.unavailable_reason(0)


needs_cuda = pytest.mark.skipif(_reason() is not None,
                                reason=f"no CUDA backend here: {_reason()}")
needs_gpu = pytest.mark.skipif(SIMULATOR or _reason() is not None,
                               reason="needs a real CUDA device (NUMBA_ENABLE_CUDASIM=0 and a GPU)")


def _rel(a, b):
    return float(np.abs(a - b).max() / np.abs(b).max())


def _points(seed, n_src, n_tgt, offset=0.0):
    rng = np.random.default_rng(seed)
    src = rng.normal(size=(n_src, 3)) + offset
    forces = rng.normal(size=(n_src, 3))
    tgt = rng.normal(size=(n_tgt, 3)) * 1.5 + offset
    return src, forces, tgt


# ---------------------------------------------------------------------------
# the kernels
# ---------------------------------------------------------------------------

@needs_cuda
@pytest.mark.parametrize("n_src,n_tgt", [(300, 200),    # targets alone: too few blocks, sources split
                                         (60, 650)])    # one source chunk per block
def test_float64_equals_the_cpu_kernel(n_src, n_tgt):
    from capswim.kernels import cuda

    src, forces, tgt = _points(0, n_src, n_tgt, offset=2.0)
    ref = cpu.stokeslet_sum(src, forces, tgt, mu=1.3)
    got = cuda.stokeslet_sum(src, forces, tgt, mu=1.3)
    assert got.shape == ref.shape and got.dtype == np.float64
    assert _rel(got, ref) < 1e-12


@needs_cuda
def test_float64_self_sum_skips_zero_distances():
    from capswim.kernels import cuda

    mesh = icosphere(2, 4.0)
    forces = np.random.default_rng(1).normal(size=mesh.nodes.shape)
    ref = cpu.stokeslet_sum(mesh.nodes, forces)
    got = cuda.stokeslet_sum(mesh.nodes, forces)
    assert np.all(np.isfinite(got))
    assert _rel(got, ref) < 1e-12


@needs_cuda
@pytest.mark.parametrize("offset", [0.0, 1000.0])
def test_mixed_is_float32_rounding_of_the_float64_sum(offset):
    # Re-centred on the sources' centre: a body 1000 radii from the origin is
    # as accurate as one at the origin (without re-centring, float32
    # coordinates there are 6e-5 apart and the error would be ~1e-4).
    from capswim.kernels import cuda

    src, forces, tgt = _points(2, 300, 200, offset=offset)
    ref = cpu.stokeslet_sum(src, forces, tgt)
    got = cuda.stokeslet_sum(src, forces, tgt, precision="mixed")
    err = _rel(got, ref)
    assert 1e-9 < err < 3e-6, err          # float32 rounding, not float64, not worse
    mesh = icosphere(2, 4.0)
    nodes = mesh.nodes + offset
    f = np.random.default_rng(3).normal(size=nodes.shape)
    err = _rel(cuda.stokeslet_sum(nodes, f, precision="mixed"), cpu.stokeslet_sum(nodes, f))
    assert 1e-9 < err < 3e-6, err


@needs_cuda
def test_low_level_dispatch_and_bad_input():
    src, forces, tgt = _points(4, 100, 50)
    ref = stokeslet_sum(src, forces, tgt, mu=0.7)
    assert _rel(stokeslet_sum(src, forces, tgt, mu=0.7, backend="cuda"), ref) < 1e-12
    with pytest.raises(ValueError, match="backend"):
        stokeslet_sum(src, forces, tgt, backend="opencl")
    with pytest.raises(ValueError, match="precision"):
        stokeslet_sum(src, forces, tgt, backend="cuda", precision="float16")
    with pytest.raises(ValueError, match="forces"):
        stokeslet_sum(src, forces[:-1], tgt, backend="cuda")


@needs_cuda
@pytest.mark.parametrize("precision,tol", [("float64", 1e-12), ("mixed", 3e-6)])
def test_far_field_rigid_body_stays_on_the_device(precision, tol):
    """Squirmer on capsule and capsule on squirmer from body-frame nodes and a pose."""
    from capswim.stepper import rotation_exponential

    body = icosphere(1, 1.0).nodes
    rot = rotation_exponential([0.3, -0.7, 0.2])
    centre = np.array([0.4, 1.1, -0.3])
    lab = centre + body @ rot.T
    capsule = icosphere(2, 4.0).nodes
    rng = np.random.default_rng(5)
    f_s, f_c = rng.normal(size=body.shape), rng.normal(size=capsule.shape)
    far = make_far_field("cuda", precision=precision, rigid_nodes=body)
    ref_from = cpu.stokeslet_sum(lab, f_s, capsule)
    ref_onto = cpu.stokeslet_sum(capsule, f_c, lab)
    assert _rel(far.from_rigid(centre, rot)(lab, f_s, capsule), ref_from) < tol
    assert _rel(far.onto_rigid(centre, rot)(capsule, f_c, lab), ref_onto) < tol
    assert _rel(far(capsule, f_c), cpu.stokeslet_sum(capsule, f_c)) < tol
    # the CPU operator is the plain kernel, bit for bit
    cpu_far = make_far_field("cpu", rigid_nodes=body)
    np.testing.assert_array_equal(cpu_far.from_rigid(centre, rot)(lab, f_s, capsule), ref_from)


_PTX_CHECK = """
import re, sys
from capswim.kernels import cuda
try:
    ptx = cuda.compile_ptx(cc=(9, 0))
except Exception as exc:
    if type(exc).__name__ in ("DynamicLibNotFoundError", "NvvmSupportError") or re.search(
            "nvvm|nvrtc|libdevice", str(exc), re.I):
        print(type(exc).__name__, str(exc)[:150]); sys.exit(77)
    raise
for name, text in ptx.items():
    print(name, len(re.findall(r"ld\\.shared", text)), len(re.findall(r"atom\\.", text)),
          len(re.findall(r"rsqrt\\.approx\\.ftz\\.f32", text)), len(re.findall(r"sqrt\\.rn\\.f64", text)))
"""


def _compiler_libraries_missing():
    """Why NVVM and NVRTC (the CUDA compiler libraries) cannot be loaded here, or None."""
    try:
        from cuda import pathfinder

        for name in ("nvvm", "nvrtc"):
            pathfinder.load_nvidia_dynamic_lib(name)
    except Exception as exc:  # noqa: BLE001 - any failure means: no compiler here
        return f"{type(exc).__name__}: {str(exc)[:120]}"
    return None


@pytest.mark.skipif(not HAVE_NUMBA_CUDA, reason="numba-cuda is not installed")
def test_the_real_compiler_takes_both_kernels():
    """PTX for sm_90 without a device: the simulator does not type-check the kernels, NVVM does."""
    missing = _compiler_libraries_missing()
    if missing is not None:
        pytest.skip(f'no CUDA compiler libraries here (pip install "numba-cuda[cu12]" brings '
                    f"them): {missing}")
    proc = subprocess.run([sys.executable, "-c", _PTX_CHECK], capture_output=True, text=True,
                          env={**os.environ, "NUMBA_ENABLE_CUDASIM": "0"}, timeout=600)
    if proc.returncode == 77:
        pytest.skip('no CUDA compiler libraries here (pip install "numba-cuda[cu12]" brings '
                    'them): ' + proc.stdout[:200])
    assert proc.returncode == 0, proc.stderr[-3000:]
    counts = {line.split()[0]: [int(v) for v in line.split()[1:]] for line in proc.stdout.splitlines()}
    shared, atomics, rsqrt32, sqrt64 = counts["float64"]
    assert shared > 0 and atomics == 3 and rsqrt32 == 0 and sqrt64 > 0     # tiles, split sums
    shared, atomics, rsqrt32, sqrt64 = counts["mixed"]
    assert shared > 0 and atomics == 3 and rsqrt32 > 0 and sqrt64 == 0     # float32 pair terms


# ---------------------------------------------------------------------------
# the coupled problem
# ---------------------------------------------------------------------------

def _tiny(backend, precision="float64"):
    return load_config(overrides=[
        "capsule.mesh_level=2", "squirmer.mesh_level=1", "run.dt=0.005", "run.t_end=0.01",
        f"numerics.backend={backend}", f"numerics.precision={precision}"])


class _SpyFarField:
    """Records which far-field sums a velocity evaluation asks for (and does them on the CPU)."""

    def __init__(self, far):
        self.far, self.calls = far, []

    def __call__(self, sources, forces, targets=None, *, mu=1.0):
        self.calls.append("capsule on capsule" if targets is None else "other")
        return self.far(sources, forces, targets, mu=mu)

    def onto_rigid(self, centre, rotation):
        def far(sources, forces, targets=None, *, mu=1.0):
            self.calls.append("capsule on squirmer")
            return self.far.onto_rigid(centre, rotation)(sources, forces, targets, mu=mu)
        return far

    def from_rigid(self, centre, rotation):
        def far(sources, forces, targets=None, *, mu=1.0):
            self.calls.append("squirmer on capsule")
            return self.far.from_rigid(centre, rotation)(sources, forces, targets, mu=mu)
        return far


def test_every_far_field_sum_goes_through_the_problems_operator():
    """No numba-cuda needed: make_problem chooses the operator, the stepper uses only it."""
    import dataclasses

    from capswim.stepper import make_problem

    problem = make_problem(_tiny("cpu"))
    assert (problem.far_field.backend, problem.far_field.precision) == ("cpu", "float64")
    np.testing.assert_array_equal(problem.far_field.rigid_nodes, problem.squirmer.body_mesh.nodes)
    spy = _SpyFarField(problem.far_field)
    state = problem.initial_state()
    r = dataclasses.replace(problem, far_field=spy).rates(state)
    assert sorted(spy.calls) == ["capsule on capsule", "capsule on squirmer", "squirmer on capsule"]
    np.testing.assert_array_equal(r.capsule_velocity, problem.rates(state).capsule_velocity)


@needs_cuda
def test_coupled_steps_equal_the_cpu_backend(monkeypatch):
    from capswim.kernels import cuda
    from capswim.stepper import make_problem

    launches = []
    launch = cuda._launch
    monkeypatch.setattr(cuda, "_launch", lambda *a: launches.append(a[0]) or launch(*a))
    runs = {}
    for backend in ("cpu", "cuda"):
        problem = make_problem(_tiny(backend))
        state = start = problem.initial_state()
        r = problem.rates(state)
        for _ in range(2):
            state, r = problem.step(state, r)
        runs[backend] = (state, r)
    (s0, r0), (s1, r1) = runs["cpu"], runs["cuda"]
    assert s1.step == 2
    moved = s0.capsule_nodes - start.capsule_nodes
    assert np.abs(moved).max() > 1e-5                      # the membrane did move
    assert _rel(s1.capsule_nodes - start.capsule_nodes, moved) < 1e-10
    assert _rel(s1.squirmer_center - start.squirmer_center,
                s0.squirmer_center - start.squirmer_center) < 1e-10
    np.testing.assert_allclose(s1.squirmer_rotation, s0.squirmer_rotation, rtol=0, atol=1e-12)
    assert _rel(r1.capsule_velocity, r0.capsule_velocity) < 1e-10
    assert _rel(r1.U, r0.U) < 1e-10 and _rel(r1.Omega, r0.Omega) < 1e-8
    # the CUDA run's far field ran on the device: three sums per evaluation, the
    # first state's and two per step
    assert launches == ["float64"] * 15
    assert r1.timing["far_field"] > 0


@needs_cuda
@pytest.mark.skipif("mixed" not in SCHEMA["numerics"]["precision"].choices,
                    reason="numerics.precision has no mixed mode yet")
def test_mixed_velocities_are_float32_rounding_of_the_cpu_ones():
    import dataclasses

    from capswim.stepper import make_problem

    cpu_problem = make_problem(_tiny("cpu"))
    state = cpu_problem.initial_state()
    h = cpu_problem.capsule.reference.mean_edge_length
    x = state.capsule_nodes + 0.05 * h * np.random.default_rng(7).normal(size=state.capsule_nodes.shape)
    state = dataclasses.replace(state, capsule_nodes=x)            # a loaded membrane
    ref = cpu_problem.rates(state)
    got = make_problem(_tiny("cuda", "mixed")).rates(state)
    err = _rel(got.capsule_velocity, ref.capsule_velocity)
    assert 1e-10 < err < 1e-5, err
    assert _rel(got.U, ref.U) < 1e-5


# ---------------------------------------------------------------------------
# CUDA asked for and absent: a clear error, exit status 2, no traceback
# ---------------------------------------------------------------------------

def test_cpu_backend_always_passes_the_check():
    check_backend("cpu", 0)
    with pytest.raises(ConfigError, match="backend"):
        check_backend("opencl", 0)


@pytest.mark.skipif(HAVE_NUMBA_CUDA, reason="numba-cuda is installed (the next test covers that case)")
def test_missing_numba_cuda_is_a_config_error():
    with pytest.raises(ConfigError, match=r"numba-cuda package is not installed.*pip install"):
        check_backend("cuda", 0)


def _cli(tmp_path, *sets, env=None, block_numba_cuda=False):
    code = ("import sys\n"
            + ("sys.modules['numba_cuda'] = None\n" if block_numba_cuda else "")
            + "from capswim.cli import main\nsys.exit(main(sys.argv[1:]))\n")
    args = ["run", "--quiet", "--out", str(tmp_path / "run"), "--set", "run.t_end=0.005",
            "--set", "capsule.mesh_level=1", "--set", "squirmer.mesh_level=0", *sets]
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True,
                          env={**os.environ, **(env or {})}, timeout=300, cwd=tmp_path)


def _assert_exit_2(proc, *words):
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("capswim: error: numerics.backend = 'cuda'")
    for w in words:
        assert w in lines[0], lines[0]


def test_cli_without_numba_cuda_exits_2(tmp_path):
    proc = _cli(tmp_path, "--set", "numerics.backend=cuda", block_numba_cuda=True)
    _assert_exit_2(proc, "numba-cuda package is not installed", 'pip install -e ".[cuda]"')
    assert not (tmp_path / "run").exists()      # checked before the run directory is made


@pytest.mark.skipif(not HAVE_NUMBA_CUDA, reason="numba-cuda is not installed")
def test_cli_without_a_device_exits_2(tmp_path):
    # device 7 does not exist on the simulator's one device nor on a one-GPU
    # machine; without the simulator and without a GPU, no device at all
    proc = _cli(tmp_path, "--set", "numerics.backend=cuda", "--set", "numerics.device=7")
    _assert_exit_2(proc, "device 7 does not exist", "numerics.device from 0 to")
    proc = _cli(tmp_path, "--set", "numerics.backend=cuda",
                env={"NUMBA_ENABLE_CUDASIM": "0", "CUDA_VISIBLE_DEVICES": ""})
    _assert_exit_2(proc, "no CUDA device is available", "NUMBA_ENABLE_CUDASIM=1")


# ---------------------------------------------------------------------------
# a real device
# ---------------------------------------------------------------------------

@pytest.mark.gpu
@needs_gpu
def test_gpu_float64_at_a_thousand_nodes_per_side():
    from capswim.kernels import cuda

    mesh = icosphere(4, 4.0)                      # 2562 nodes
    forces = np.random.default_rng(6).normal(size=mesh.nodes.shape)
    ref = cpu.stokeslet_sum(mesh.nodes, forces)
    assert _rel(cuda.stokeslet_sum(mesh.nodes, forces), ref) < 1e-12
    err = _rel(cuda.stokeslet_sum(mesh.nodes, forces, precision="mixed"), ref)
    assert 1e-9 < err < 3e-6
