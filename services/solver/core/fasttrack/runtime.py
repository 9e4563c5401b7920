"""The FaceLandmarker's own networks, read from ``face_landmarker.task`` and run directly.

The ``.task`` file is a zip: ``face_detector.tflite`` (BlazeFace short range, 1×128×128×3),
``face_landmarks_detector.tflite`` (the 478-point mesh, 1×256×256×3), ``face_blendshapes.tflite``
(1×146×2 → 52 scores) and ``geometry_pipeline_metadata_landmarks.binarypb`` (the canonical face).
They are read into memory once; nothing is ever downloaded.

Backends: **LiteRT** (``ai-edge-litert``, XNNPACK, one thread), a dependency. **OpenVINO**
(``backend="openvino"``, fp32; its CPU plugin reads the ``.tflite`` itself) is an optional extra
(``pip install -e '.[openvino]'``). ``"auto"`` (:func:`fastest_backend`; the solver's
``--tracker-runtime auto``) runs the mesh network on OpenVINO only where it is installed and,
timed on both, interleaved, once per process, takes at most :data:`AUTO_MARGIN` of LiteRT's CPU
time; the detector and the int8 blendshape network stay on LiteRT. OpenVINO's lead is largest on
CPUs without AVX-512 (the 2-core AMD EPYC of issue 12: 10.0 against 12.9 ms). LiteRT stays the
default: in the whole show here (``ez3d bench solver --fps 30,60``, the runtimes alternated, load
≈ 4.5, 2026-12-16) OpenVINO took 1.4–2.2 ms less solver CPU a pair (17.2–18.3 against 19.4–19.6)
and gave 10 % more pairs at 60 fps (43.6–44.8 against 39.5–40.0), but its latency was worse at
30 fps (p99 47.7–55.1 against 31.9–37.8 ms; a view's wall time runs above its CPU time when the
cores are contended, ``ez3d bench tracker``: 9.2 against 6.0 ms), and the show's latency bound
comes first.

Measured side by side on this project's 2-core Intel Xeon (KVM; AVX-512, AMX), one thread each,
CPU time per run, median of 300 interleaved runs of the landmark network (256×256): LiteRT 5.2 ms,
OpenVINO fp32 3.8 ms (4.2 against 5.3 in a later run), same output to 1e-3 px; but a whole tracked
view (crop, networks, smoothing, geometry, blendshapes) is 8.0 ms against 7.3 ms (10 % less), and
in ``ez3d bench tracker`` (the stock graph interleaved) the stock/fast ratio was 1.27 with OpenVINO
against 1.24 with LiteRT. OpenVINO bf16 (``"openvino-bf16"``, AMX) runs the landmark network in
2.7 ms but moves the mesh 0.2–0.55 px (median) away from the stock graph.

Precisions (LiteRT only; :data:`PRECISIONS`, :func:`network`): ``"float"`` runs the shipped
networks; ``"int8-blendshapes"`` (FastTracker's default) runs the blendshape network with int8
weights (dynamic range, :mod:`.quantize`, derived in memory at start from the shipped bytes; its
first two convolutions, which read the raw landmark coordinates, stay float32); ``"int8"`` does
the same to the landmark network (its three output heads stay float32). ``ez3d bench tracker
--precision float,int8-blendshapes,int8`` on the same machine (all 930 views of
../shared/data/videos, 781 with a face; the stock graph 9.55 ms per view in the same run), wall ms
per view p50 (CPU ms), agreement with the stock graph on the views both found:

================  ============  ===========================  =========  =======
precision         ms per view   landmark px median / p99     score MAE  found
================  ============  ===========================  =========  =======
float             7.83 (8.04)   0.026 / 0.26                 0.0008     100 %
int8-blendshapes  7.22 (7.42)   0.026 / 0.26 (the same)      0.0023     100 %
int8              12.98 (13.13) 0.593 / 2.81                 0.0110     100 %
================  ============  ===========================  =========  =======

Per clip, ``int8-blendshapes`` scores 0.0017–0.0027 MAE; on the synthetic performer (240 views,
both sides): 7.61 / 7.01 / 12.72 ms, 0.009 / 0.009 / 0.473 px median, MAE 0.0002 / 0.0020 /
0.0099. An earlier run gave 8.36 / 7.55 / 13.32 ms: the int8 blendshape network saves 0.6–0.8 ms
per view (alone: 0.60 → 0.25 ms). The landmark network in int8 is *slower* here (10.3 against
5.2 ms: XNNPACK's dynamically quantized convolutions lose on its 8–16-channel 128×128 layers;
quantizing only the ≤ 16×16 layers gains 0.5 ms at 0.35 tensor-px median error) and misses the
0.3 px target on every clip, so it is there to be measured (on AVX2-only CPUs, for one), not
used. Under ``qemu-x86_64 -cpu Haswell`` (XNNPACK's AVX2 kernels) the int8 blendshape network's
scores are within 0.017 (mean 3e-4) of the native AVX-512 ones and as far from the float
network (MAE 0.0020) as natively; the float landmark network's output is bit-identical.

Also measured, not kept (no gain at equal output): both views in one invocation (the input
resized to batch 2: identical outputs, 5.75–5.8 against 5.3–5.5 ms CPU per view), two interpreters
on two threads (3.5 ms wall per view when the second core is free, but 5.9–6.0 ms CPU: 12 % more), float16 → float32 folding of the
weights (XNNPACK folds the ``DEQUANTIZE`` ops at load: identical outputs, same speed), XNNPACK
flags through LiteRT's ``CompiledModel`` (none faster but ``FORCE_FP16``: −10 % at 0.34 tensor-px
median error), ``experimental_default_delegate_latest_features`` (slower, 6.2 ms), YNNPACK (not
in this wheel), ``cv2.warpAffine`` for the (affine) crop (0.03 ms less on a fresh frame, a few
pixels one level off the stock crop).
"""
from __future__ import annotations

import threading
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

DETECTOR = "face_detector.tflite"
LANDMARKS = "face_landmarks_detector.tflite"
BLENDSHAPES = "face_blendshapes.tflite"
GEOMETRY = "geometry_pipeline_metadata_landmarks.binarypb"
BACKENDS = ("litert", "openvino", "openvino-bf16")
AUTO = "auto"                  # the mesh network on whichever of litert / openvino is faster here
AUTO_MARGIN = 0.9              # OpenVINO is chosen only at ≤ 90 % of LiteRT's CPU time
AUTO_RUNS = 25                 # timed runs of each (after 3 warm-ups), interleaved
# Which networks run with int8 weights (:mod:`.quantize`, derived in memory from the shipped ones)
# at each precision, and the convolutions each keeps in float32: the blendshape network's first
# two (they read the raw landmark coordinates: int8 there costs 3× the score error), the mesh
# network's three output heads (int8 there doubles the landmark error).
PRECISIONS = ("float", "int8-blendshapes", "int8")
INT8_NETWORKS = {"float": (), "int8-blendshapes": ("blendshapes",), "int8": ("landmarks", "blendshapes")}
INT8_KEEP_FLOAT = {"landmarks": {"keep_last": 3}, "blendshapes": {"keep_first": 2}}


@dataclass(frozen=True)
class TaskFiles:
    """The bytes of the four files inside a ``face_landmarker.task``."""

    detector: bytes
    landmarks: bytes
    blendshapes: bytes
    geometry: bytes


def read_task(path: str | Path) -> TaskFiles:
    """The networks and the geometry metadata from the ``.task`` zip at ``path``."""
    with zipfile.ZipFile(path) as z:
        return TaskFiles(*(z.read(n) for n in (DETECTOR, LANDMARKS, BLENDSHAPES, GEOMETRY)))


def network(files: TaskFiles, name: str, precision: str = "float") -> bytes:
    """The ``.tflite`` bytes of network ``name`` (``detector``, ``landmarks``, ``blendshapes``) at
    ``precision`` (one of :data:`PRECISIONS`): the shipped bytes, or their int8 derivative."""
    if precision not in PRECISIONS:
        raise ValueError(f"unknown precision {precision!r} (one of {', '.join(PRECISIONS)})")
    content = getattr(files, name)
    if name not in INT8_NETWORKS[precision]:
        return content
    from . import quantize

    return quantize.derive(content, "int8", **INT8_KEEP_FLOAT[name])


class LiteRTNetwork:
    """One network on LiteRT's interpreter (XNNPACK). ``run(x)`` copies ``x`` into the input
    tensor, invokes, and returns the outputs in the model's output order (copies)."""

    backend = "litert"

    def __init__(self, content: bytes, num_threads: int = 1):
        from ai_edge_litert.interpreter import Interpreter   # heavy: import on use

        self._it = Interpreter(model_content=content, num_threads=num_threads)
        self._it.allocate_tensors()
        inp = self._it.get_input_details()[0]
        self._in = inp["index"]
        self.input_shape = tuple(int(v) for v in inp["shape"])
        self._out = [d["index"] for d in self._it.get_output_details()]

    def run(self, x: np.ndarray) -> list[np.ndarray]:
        self._it.set_tensor(self._in, x)
        self._it.invoke()
        return [self._it.get_tensor(i) for i in self._out]


class OpenVINONetwork:
    """One network on OpenVINO's CPU plugin, which reads ``.tflite`` itself (optional backend;
    fp32 unless ``precision`` says otherwise: bf16 is faster on AMX CPUs but moves the mesh by
    ~0.2 px)."""

    backend = "openvino"

    def __init__(self, content: bytes, num_threads: int = 1, precision: str = "f32"):
        import openvino as ov   # optional: not a dependency of the project

        core = ov.Core()
        model = _read_tflite(core, content)
        shape = [int(d.get_length()) if d.is_static else 1 for d in model.inputs[0].get_partial_shape()]
        model.reshape({model.inputs[0]: shape})
        compiled = core.compile_model(model, "CPU", {"INFERENCE_NUM_THREADS": num_threads,
                                                     "PERFORMANCE_HINT": "LATENCY",
                                                     "INFERENCE_PRECISION_HINT": precision})
        self._outputs = list(compiled.outputs)
        self._req = compiled.create_infer_request()
        self.input_shape = tuple(shape)

    def run(self, x: np.ndarray) -> list[np.ndarray]:
        res = self._req.infer({0: x})
        return [np.array(res[o]) for o in self._outputs]


def _read_tflite(core, content: bytes):
    """OpenVINO reads a TFLite model from a file only: a private temporary copy, removed at once."""
    import tempfile

    with tempfile.TemporaryDirectory(prefix="ez3d-ov-") as d:
        p = Path(d) / "model.tflite"
        p.write_bytes(content)
        return core.read_model(str(p))


def openvino_available() -> bool:
    import importlib.util

    return importlib.util.find_spec("openvino") is not None


def open_network(content: bytes, backend: str = "litert", num_threads: int = 1):
    """A network on ``backend``: ``litert``, ``openvino`` (fp32) or ``openvino-bf16``."""
    if backend == "litert":
        return LiteRTNetwork(content, num_threads)
    if backend in ("openvino", "openvino-bf16"):
        if not openvino_available():
            raise ValueError(f"backend {backend!r} needs the openvino package (pip install openvino); "
                             "the default backend is litert")
        return OpenVINONetwork(content, num_threads, "bf16" if backend.endswith("bf16") else "f32")
    raise ValueError(f"unknown backend {backend!r} (one of {', '.join(BACKENDS)})")


_FASTEST: dict[int, tuple[str, dict[str, float]]] = {}
_MEASURING = threading.Lock()   # the solver builds both views' trackers at once: one measures


def choose(cpu_ms: dict[str, float], margin: float = AUTO_MARGIN) -> str:
    """The backend to run on from each one's median CPU ms: OpenVINO only when it takes at most
    ``margin`` of LiteRT's time (it costs a temporary model file and 100 MB+ of package)."""
    ov = cpu_ms.get("openvino")
    if ov is not None and "litert" in cpu_ms and ov <= margin * cpu_ms["litert"]:
        return "openvino"
    return "litert"


def fastest_backend(content: bytes, runs: int = AUTO_RUNS) -> tuple[str, dict[str, float]]:
    """(backend, median CPU ms of one run on each) for network ``content``, measured once per
    process (threads that ask meanwhile wait for it): LiteRT alone when OpenVINO is not installed
    (or fails to load the network)."""
    with _MEASURING:
        return _fastest(content, runs)


def _fastest(content: bytes, runs: int) -> tuple[str, dict[str, float]]:
    key = hash(content)
    if key in _FASTEST:
        return _FASTEST[key]
    if not openvino_available():
        _FASTEST[key] = ("litert", {})
        return _FASTEST[key]
    import time

    try:
        nets = {b: open_network(content, b) for b in ("litert", "openvino")}
    except Exception as e:      # noqa: BLE001 — a broken optional runtime must not stop the tracker
        import logging

        logging.getLogger(__name__).warning("openvino cannot run the network (%s): litert", e)
        _FASTEST[key] = ("litert", {})
        return _FASTEST[key]
    x = np.zeros(next(iter(nets.values())).input_shape, np.float32) + 0.5
    times: dict[str, list[float]] = {b: [] for b in nets}
    for i in range(runs + 3):
        for b, net in nets.items():
            c = time.process_time()
            net.run(x)
            if i >= 3:
                times[b].append((time.process_time() - c) * 1e3)
    cpu = {b: round(float(np.median(v)), 3) for b, v in times.items()}
    _FASTEST[key] = (choose(cpu), cpu)
    return _FASTEST[key]
