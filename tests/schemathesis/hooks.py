"""Schemathesis hooks for weldvision, loaded by run.sh through the generated schemathesis.toml.

1. Realistic bodies (unless WV_ST_REALISTIC=0). The OpenAPI document types every multipart
   JSON field (`pattern`, `machine`, `offsets`, ...) as a bare string and every file as opaque
   bytes, so generated forms never get past `invalid_parameter` / `unsupported_image`; the JSON
   bodies' matrices and vectors have no lengths in the schema, so they rarely come out 3×3.
   About two in three positive cases of the body-taking operations get a body of the right
   shape instead: real image files (made by `weldvision synth` in run.sh, directory in
   $WV_ST_FIXTURES, sometimes truncated or with bytes flipped) and well-formed JSON with
   hypothesis-drawn, often absurd, numbers, so the decoders, detectors, solvers and the store
   behind them are fuzzed too. Negative cases are left alone.
2. Explicit examples for POST /v1/models (the inputs that found bugs), run in every examples
   phase; added to schemathesis' copy of the document, not to the served one.
3. A deserializer for the YAML exports (see there), without which schemathesis 4.32.5 crashes
   on GET /v1/models/{id}?format=opencv-yaml.
4. A failure filter for one heuristic that misreads a documented answer (404 `no_pose`).
"""

from __future__ import annotations

import glob
import json
import os

import schemathesis
from hypothesis import strategies as st
from schemathesis.core.parameters import ParameterLocation
from schemathesis.generation.modes import GenerationMode

FIXTURES = os.environ.get("WV_ST_FIXTURES", "")
REALISTIC = os.environ.get("WV_ST_REALISTIC", "1") != "0"


def _files(pattern: str) -> list[bytes]:
    out = []
    for path in sorted(glob.glob(os.path.join(FIXTURES, pattern))):
        with open(path, "rb") as f:
            out.append(f.read())
    return out


CALIB = _files("calib/*.png")
LASER = _files("laser/plane/*.png")
BEAD = _files("bead/*.jpg")
OTHER = _files("laser/*.png")
ALL_IMAGES = CALIB + LASER + BEAD + OTHER


def _mangle(data: bytes) -> st.SearchStrategy[bytes]:
    """The image itself, truncated, or with a few bytes flipped in the header or body."""
    n = len(data)
    return st.one_of(
        st.just(data),
        st.integers(0, max(n - 1, 0)).map(lambda k: data[:k]),
        st.tuples(st.integers(0, min(n - 1, 64)), st.integers(0, 255)).map(
            lambda t: data[: t[0]] + bytes([t[1]]) + data[t[0] + 1 :]
        ),
        st.tuples(st.integers(0, max(n - 1, 0)), st.binary(min_size=1, max_size=16)).map(
            lambda t: data[: t[0]] + t[1] + data[t[0] + len(t[1]) :]
        ),
    )


def image(pool: list[bytes]) -> st.SearchStrategy[bytes]:
    if not pool:
        return st.binary(max_size=64)
    return st.one_of(st.sampled_from(pool), st.sampled_from(ALL_IMAGES).flatmap(_mangle))


def images(pool: list[bytes], max_size: int, min_size: int = 0) -> st.SearchStrategy[list[bytes]]:
    return st.one_of(
        st.just(pool) if pool else st.just([]),  # the whole set, as a client would send it
        st.lists(image(pool), min_size=min_size, max_size=max_size),
    )


# Numbers: mostly sane, sometimes extreme (huge, tiny, zero, past f64's range when summed).
# NaN/inf are left out on purpose (json.dumps would write invalid JSON, which the plain
# schemathesis cases cover). one_of has no weights, so the sane branch is listed three times.
sane = st.floats(-1000, 1000, allow_nan=False)
extreme = st.one_of(
    st.sampled_from([0.0, -0.0, 1e-300, -1e-300, 1e300, -1e300, 1e308, -1e308, 1.7976931348623157e308]),
    st.integers(-(2**63), 2**64),
)
num = st.one_of(sane, sane, sane, extreme)
count = st.integers(1, 4000)
small_int = st.one_of(count, count, count, st.sampled_from([0, -1, 2**31, 2**32 + 1, -(2**31)]))
# Finite coordinates whose differences overflow to ±inf (1e308 − (−1e308)) are listed outright:
# random draws seldom pair them, and they are the ones that break derived poses and planes.
OVERFLOWING = [[0.0, 1e308, 0.0], [0.0, -1e308, 0.0], [1.7976931348623157e308, -1.7976931348623157e308, 1e308]]
vec3 = st.one_of(
    st.lists(num, min_size=3, max_size=3),
    st.lists(num, min_size=3, max_size=3),
    st.sampled_from(OVERFLOWING),
    st.lists(num, min_size=0, max_size=4),
)
flag = st.sampled_from(["true", "false"])  # a multipart field is text


def js(strategy: st.SearchStrategy) -> st.SearchStrategy[str]:
    return strategy.map(json.dumps)


GOOD_PATTERN = {"kind": "chessboard", "cols": 9, "rows": 6, "square_mm": 20}
pattern_obj = st.one_of(
    st.just(GOOD_PATTERN),
    st.fixed_dictionaries({"kind": st.just("chessboard"), "cols": st.just(9), "rows": st.just(6), "square_mm": num}),
    st.fixed_dictionaries(
        {
            "kind": st.sampled_from(["chessboard", "circles", "asymmetric_circles", "charuco", "nope"]),
            "cols": small_int,
            "rows": small_int,
            "square_mm": num,
        },
        optional={
            "marker_mm": num,
            "dictionary": st.sampled_from(["DICT_4X4_50", "DICT_5X5_100", "DICT_6X6_250", "x", ""]),
        },
    ),
)
options_obj = st.fixed_dictionaries(
    {},
    optional={
        k: st.booleans()
        for k in [
            "fix_aspect_ratio",
            "fix_principal_point",
            "zero_tangential",
            "fix_k3",
            "rational_model",
            "reject_outliers",
        ]
    },
)
machine_obj = st.fixed_dictionaries(
    {"cnc_origin": vec3, "cnc_capture": vec3},
    optional={"grid_to_machine": st.sampled_from(["x,y", "x,-y", "-y,x", "z,x", "x,x", "y", "", "x,y,z"])},
)
seeds = st.lists(st.lists(num, min_size=0, max_size=3), min_size=0, max_size=3)
measure_request = st.fixed_dictionaries(
    {"measure": st.lists(st.sampled_from(["width", "depth", "pose", "position"]), min_size=1, max_size=4)},
    optional={
        "width": st.fixed_dictionaries({}, optional={"seeds": seeds}),
        "position": st.fixed_dictionaries(
            {},
            optional={"target": st.sampled_from(["largest", "nearest_centre", "template", ""]), "z_mm": num},
        ),
        "mode": st.sampled_from(["lossless", "live", "x"]),
    },
)


# JSON bodies: the right shapes (3×3, 3-vectors, ...) with drawn numbers.
def mat(rows: int, cols: int) -> st.SearchStrategy[list]:
    return st.lists(st.lists(num, min_size=cols, max_size=cols), min_size=rows, max_size=rows)


ROTATIONS = [
    [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
    [[1, 0, 0], [0, -1, 0], [0, 0, -1]],
    [[0, -1, 0], [1, 0, 0], [0, 0, 1]],
]
rotation = st.one_of(*[st.sampled_from(ROTATIONS)] * 3, mat(3, 3))
in_front = st.tuples(sane, sane, st.floats(50, 1000)).map(list)  # grid origin in front of the camera
camera_matrix = st.one_of(
    st.tuples(num, num, num, num).map(lambda t: [[t[0], 0, t[1]], [0, t[2], t[3]], [0, 0, 1]]),
    mat(3, 3),
)
external_pose = st.fixed_dictionaries({"R_cw": rotation, "t_cw": st.one_of(in_front, in_front, vec3), "machine": machine_obj})
pixel = st.one_of(st.lists(num, min_size=2, max_size=2), st.lists(num, max_size=3))
JSON_BODIES = {
    ("POST", "/v1/models"): st.fixed_dictionaries(
        {
            "K": camera_matrix,
            "dist": st.one_of(*(st.lists(num, min_size=n, max_size=n) for n in (4, 5, 8)), st.lists(num, max_size=9)),
            "image_size": st.fixed_dictionaries({"width": small_int, "height": small_int}),
        },
        optional={"name": st.text(max_size=20), "pose": external_pose, "rms_px": num},
    ),
    ("PUT", "/v1/models/{id}/extrinsics"): external_pose,
    ("POST", "/v1/models/{id}/project"): st.fixed_dictionaries(
        {"pixels": st.lists(pixel, max_size=5)},
        optional={"plane": st.fixed_dictionaries({"n": vec3, "d": num})},
    ),
    ("POST", "/v1/models/{id}/crosshair"): st.fixed_dictionaries(
        {
            "l_mm": st.one_of(st.lists(num, min_size=4, max_size=4), st.lists(num, max_size=5)),
            "image_distance_mm": num,
            "pixel_mm": num,
            "fan_deg": num,
        },
        optional={
            "points": st.fixed_dictionaries({k: pixel for k in ("centre", "top", "bottom", "left", "right")}),
            "principal_px": pixel,
        },
    ),
}


def realistic(path: str, method: str = "POST") -> st.SearchStrategy[dict] | None:
    if (method, path) in JSON_BODIES:
        return JSON_BODIES[(method, path)]
    if method != "POST":
        return None
    if path == "/v1/models/calibrate":
        return st.fixed_dictionaries(
            {"images": images(CALIB, 8, min_size=1), "pattern": js(pattern_obj)},
            optional={"options": js(options_obj), "name": st.text(max_size=20), "rerun": flag},
        )
    if path == "/v1/models/{id}/extrinsics":
        return st.fixed_dictionaries(
            {"image": image(CALIB), "machine": js(machine_obj)},
            optional={"pattern": js(pattern_obj)},
        )
    if path == "/v1/models/{id}/laser-plane":
        return st.fixed_dictionaries(
            {"images": images(LASER, 6, min_size=1), "offsets": js(st.one_of(st.just([0, 2, 4, 6]), st.lists(num, max_size=6)))},
            optional={
                "method": st.sampled_from(["offsets", "board", "x"]),
                "pattern": js(pattern_obj),
            },
        )
    if path == "/v1/models/{id}/scale":
        marks = st.lists(st.lists(num, min_size=0, max_size=3), max_size=6)
        return st.fixed_dictionaries(
            {"image": image(OTHER + CALIB + BEAD), "range_mm": num.map(str), "origin": js(vec3)},
            optional={
                "marks": js(marks),
                "distances": js(st.lists(st.lists(num, min_size=0, max_size=4), max_size=6)),
            },
        )
    if path == "/v1/models/{id}/measure":
        return st.fixed_dictionaries(
            {"image": image(BEAD + OTHER + CALIB)},
            optional={"request": js(measure_request)},
        )
    return None


def _is_positive(case) -> bool:
    # The whole case, not only its body: a case made negative through another component
    # (say the path id, which a dictionary then replaced by a real one) would otherwise be
    # judged by negative_data_rejection on our well-formed body.
    meta = case.meta
    if meta is None or meta.generation.mode != GenerationMode.POSITIVE:
        return False
    return all(info.mode == GenerationMode.POSITIVE for info in meta.components.values())


def _with_body(case, body):
    # Each drawn case is a fresh object, so its body is replaced in place. Not with a plain
    # assignment: that marks the body modified, and schemathesis 4.32.5 then re-validates it and
    # calls every body holding bytes negative (`contains_binary`), so negative_data_rejection
    # would flag the server's 200s. The body is positive by construction (every field typed as
    # the schema says; the schema cannot tell good JSON-in-a-string from bad), so the metadata
    # is kept: the new body's hash is recorded as already validated.
    object.__setattr__(case, "body", body)
    meta = case._meta
    if meta is not None and ParameterLocation.BODY in meta.components:
        meta.update_validated_hash(ParameterLocation.BODY, case._hash_container(body))
    return case


@schemathesis.hook
def flatmap_case(context, case):
    # Only positive cases: a negative case's metadata names the schema violations it was made
    # with, and the negative_data_rejection check would judge our body by them.
    op = context.operation
    if not REALISTIC or op is None or not isinstance(case.body, dict):
        return st.just(case)
    extra = realistic(op.path, op.method.upper())
    if extra is None or not _is_positive(case):
        return st.just(case)
    realistic_case = extra.map(lambda body: _with_body(case, body))
    return st.one_of(st.just(case), realistic_case, realistic_case)  # about 2 in 3 replaced


# ---------------------------------------------------------------- YAML exports
# GET /v1/models/{id}?format=opencv-yaml|ros-yaml answers `application/yaml`, documented as
# `{"type": "string"}` (the raw text). Schemathesis' built-in YAML deserializer would parse the
# text into a mapping (which then never matches `type: string`) and chokes on OpenCV's
# `%YAML:1.0` directive and `!!opencv-matrix` tags (in 4.32.5 the error escapes from its
# resource recorder and kills the worker thread, silently ending that operation's fuzzing).
# This one checks the text parses as YAML (OpenCV's dialect allowed) and hands back the text.
import yaml  # noqa: E402
from schemathesis.core import media_types as _media_types  # noqa: E402


class _OpenCvLoader(yaml.SafeLoader):
    pass


_OpenCvLoader.add_multi_constructor("tag:yaml.org,2002:opencv-", lambda loader, suffix, node: loader.construct_mapping(node))


def _yaml_text(ctx, response):
    text = response.content.decode(response.encoding or "utf-8")
    body = text
    if body.startswith("%YAML:1.0"):  # OpenCV FileStorage's own header line
        body = body.split("\n", 1)[1] if "\n" in body else ""
    try:
        yaml.load(body, _OpenCvLoader)
    except yaml.YAMLError as exc:
        raise ValueError(f"not YAML: {exc}") from None
    return text


for _mt in _media_types.YAML_MEDIA_TYPES:
    schemathesis.deserializer(_mt)(_yaml_text)


# ---------------------------------------------------------------- explicit examples
# Cases every run sends in its examples phase, whatever the random draws: added to the loaded
# copy of the document only (the served one is untouched). They are the inputs that found bugs
# before, so a rerun after a fix shows whether the fix holds.
CAMERA = {"K": [[800, 0, 320], [0, 800, 240], [0, 0, 1]], "dist": [0, 0, 0, 0, 0], "image_size": {"width": 640, "height": 480}}
IMPORT_EXAMPLES = {
    "plain": {"value": dict(CAMERA, name="st example")},
    "with_pose": {
        "value": dict(
            CAMERA,
            name="st example with pose",
            pose={
                "R_cw": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
                "t_cw": [0, 0, 300],
                "machine": {"cnc_origin": [0, 0, 0], "cnc_capture": [10, 20, 30], "grid_to_machine": "x,-y"},
            },
        )
    },
    # Finite readings whose difference overflows f64: the pose's t_wn / t_nc become ±inf.
    "overflowing_machine_readings": {
        "value": dict(
            CAMERA,
            name="st example overflow",
            pose={
                "R_cw": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
                "t_cw": [0, 0, 300],
                "machine": {"cnc_origin": [0, -1e308, 0], "cnc_capture": [0, 1e308, 0]},
            },
        )
    },
}


@schemathesis.hook
def before_load_schema(context, raw_schema):
    try:
        content = raw_schema["paths"]["/v1/models"]["post"]["requestBody"]["content"]["application/json"]
    except KeyError:
        return
    content.setdefault("examples", {}).update(IMPORT_EXAMPLES)


# ---------------------------------------------------------------- failure filter
# ensure_resource_availability (ST302) takes any 404 on a just-created model as "created resource
# not found". A model imported without a pose answers 404 `no_pose` on /pose, /project and
# /laser-plane, as the document says (a sub-resource not set yet), so those are dropped; a 404
# with any other code (e.g. `model_not_found` right after creation) still fails the run.
DOCUMENTED_SUBRESOURCE_404 = {"no_pose"}


@schemathesis.hook
def filter_failure(context, failure, case, response):
    if getattr(failure, "code", None) != "ST302" or response is None or response.status_code != 404:
        return True
    try:
        code = json.loads(response.content).get("code")
    except (ValueError, AttributeError):
        return True
    return code not in DOCUMENTED_SUBRESOURCE_404
