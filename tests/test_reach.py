"""The reaching phase's geometry and localisers: against OpenCV, the simulator's renderer and MuJoCo's ray caster,
Molmo-format answers and a local HTTP server."""

from __future__ import annotations

import base64
import dataclasses
import http.server
import json
import socket
import sys
import threading
import time
import types

import cv2
import jax
import mujoco
import numpy as np
import pytest

from conftest import TEST_IMAGE
from vital_jax.envs import Batched, env_preset, registry
from vital_jax.reach import (TARGET_PROMPTS, Detection, Localiser, LocaliserError, MolmoHTTPLocaliser, MolmoLocaliser,
                             MolmoParseError, NotFound, OracleLocaliser, deproject, depth_at, detection_from_molmo,
                             parse_molmo_points, project, undistort)

# A RealSense D435-like colour camera at 640 x 480, and moderate distortion of the size such cameras report.
INTRINSICS = {"fx": 615.0, "fy": 612.0, "cx": 321.5, "cy": 238.2}
WIDTH, HEIGHT = 640, 480
MODERATE = (0.12, -0.25, 0.0015, -0.0012, 0.1)
CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)  # iterate OpenCV to convergence


def _camera_matrix(intrinsics=INTRINSICS):
    return np.array([[intrinsics["fx"], 0, intrinsics["cx"]], [0, intrinsics["fy"], intrinsics["cy"]], [0, 0, 1]])


def _random_extrinsics(rng):
    """A random rigid camera-to-robot transform (4, 4)."""
    q, r = np.linalg.qr(rng.standard_normal((3, 3)))
    rotation = q * np.sign(np.diag(r))
    if np.linalg.det(rotation) < 0:
        rotation[:, 0] *= -1
    extrinsics = np.eye(4)
    extrinsics[:3, :3], extrinsics[:3, 3] = rotation, rng.uniform(-1, 1, 3)
    return extrinsics


def _points_in_view(rng, extrinsics, count):
    """Robot-frame points (count, 3) in front of the camera, inside the 640 x 480 image, 0.2-3 m deep."""
    pixels = rng.uniform([0, 0], [WIDTH, HEIGHT], (count, 2))
    depth = rng.uniform(0.2, 3.0, count)
    rays = np.concatenate([(pixels - [INTRINSICS["cx"], INTRINSICS["cy"]]) / [INTRINSICS["fx"], INTRINSICS["fy"]],
                           np.ones((count, 1))], axis=1)
    return (rays * depth[:, None]) @ extrinsics[:3, :3].T + extrinsics[:3, 3]


# ---- geometry ------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("distortion", [None, MODERATE])
def test_project_deproject_round_trip(distortion):
    rng = np.random.default_rng(0)
    for _ in range(5):
        extrinsics = _random_extrinsics(rng)
        for point in _points_in_view(rng, extrinsics, 40):
            pixel = project(point, INTRINSICS, extrinsics, distortion)
            depth = (extrinsics[:3, :3].T @ (point - extrinsics[:3, 3]))[2]
            back = deproject(pixel, depth, INTRINSICS, extrinsics, distortion)
            assert back.dtype == np.float64 and back.shape == (3,)
            np.testing.assert_allclose(back, point, rtol=0, atol=1e-6)


def test_distortion_moves_pixels():
    """The round trip above would pass with the distortion ignored on both sides: show it is applied."""
    extrinsics = np.eye(4)
    corner = np.array([0.4, 0.3, 1.0])
    assert np.linalg.norm(project(corner, INTRINSICS, extrinsics, MODERATE)
                          - project(corner, INTRINSICS, extrinsics)) > 3.0  # about 5 px here


@pytest.mark.parametrize("seed", range(5))
def test_undistort_matches_opencv(seed):
    rng = np.random.default_rng(seed)
    # Moderate enough that every pixel of the image has an undistorted point (see the test after next).
    distortion = rng.uniform([-0.15, -0.1, -0.003, -0.003, -0.05], [0.15, 0.1, 0.003, 0.003, 0.05])
    pixels = rng.uniform([0, 0], [WIDTH, HEIGHT], (200, 2))
    expected = cv2.undistortPoints(pixels.reshape(-1, 1, 2), _camera_matrix(), distortion, criteria=CRITERIA)
    np.testing.assert_allclose(undistort(pixels, INTRINSICS, distortion), expected.reshape(-1, 2), rtol=0, atol=1e-9)


@pytest.mark.parametrize("distortion", [None, MODERATE])
def test_project_matches_opencv(distortion):
    rng = np.random.default_rng(1)
    extrinsics = _random_extrinsics(rng)
    points = _points_in_view(rng, extrinsics, 100)
    # OpenCV takes the robot-to-camera transform.
    rvec, _ = cv2.Rodrigues(extrinsics[:3, :3].T)
    tvec = -extrinsics[:3, :3].T @ extrinsics[:3, 3]
    expected, _ = cv2.projectPoints(points, rvec, tvec, _camera_matrix(),
                                    np.zeros(5) if distortion is None else np.array(distortion))
    ours = np.stack([project(p, INTRINSICS, extrinsics, distortion) for p in points])
    np.testing.assert_allclose(ours, expected.reshape(-1, 2), rtol=0, atol=1e-8)


def test_intrinsics_as_object_and_extrinsics_as_lists():
    as_object = types.SimpleNamespace(**INTRINSICS)
    extrinsics = _random_extrinsics(np.random.default_rng(2))
    pixel = (100.3, 50.8)
    np.testing.assert_array_equal(deproject(pixel, 1.2, as_object, extrinsics.tolist()),
                                  deproject(pixel, 1.2, INTRINSICS, extrinsics))


def test_depth_window_median_ignores_holes():
    depth = np.full((20, 30), 2.0, np.float32)
    depth[9:12, 14:17] = [[0.0, np.nan, 1.0], [1.02, 0.0, np.inf], [1.01, -1.0, 0.99]]  # a 3 x 3 window at (15, 10)
    assert depth_at(depth, (15.5, 10.2), window=3) == pytest.approx(1.005)  # median of 1.0, 1.02, 1.01, 0.99
    with pytest.raises(ValueError, match="no valid depth"):
        depth_at(depth, (15.5, 10.2), window=1)  # the pixel itself is a hole
    depth[9:12, 14:17] = [[0.0, np.nan, 0.0], [0.0, 0.0, np.nan], [-0.5, 0.0, np.inf]]
    with pytest.raises(ValueError, match="no valid depth"):
        depth_at(depth, (15.5, 10.2), window=3)
    assert depth_at(depth, (15.5, 10.2), window=5) == 2.0  # the wider window reaches valid pixels
    assert depth_at(depth, (30.0, 20.0), window=3) == 2.0  # the far corner reads the last pixel, window cut
    extrinsics = np.eye(4)
    np.testing.assert_allclose(deproject((15.5, 10.2), depth, INTRINSICS, extrinsics, window=5),
                               deproject((15.5, 10.2), 2.0, INTRINSICS, extrinsics))


def test_depth_window_reads_the_pixel_under_the_point():
    depth = np.arange(1, 13, dtype=np.float64).reshape(3, 4)  # row i, column j holds 4 i + j + 1
    assert depth_at(depth, (2.99, 1.0), window=1) == 7.0  # column floor(2.99) = 2, row 1


def _bad_inputs():
    eye = np.eye(4)
    sheared = np.eye(4)
    sheared[0, 1] = 0.3
    return {
        "pixel shape": dict(pixel=(1.0, 2.0, 3.0)),
        "pixel nan": dict(pixel=(np.nan, 2.0)),
        "depth zero": dict(depth=0.0),
        "depth negative": dict(depth=-1.0),
        "depth nan": dict(depth=np.nan),
        "depth 3d": dict(depth=np.ones((2, 2, 2))),
        "pixel outside the depth image": dict(depth=np.ones((4, 4)), pixel=(10.0, 1.0)),
        "even window": dict(depth=np.ones((4, 4)), window=2),
        "extrinsics shape": dict(extrinsics=np.eye(3)),
        "extrinsics nan": dict(extrinsics=np.where(eye == 1, np.nan, 0)),
        "extrinsics bottom row": dict(extrinsics=np.vstack([eye[:3], [1, 0, 0, 1]])),
        "extrinsics not rigid": dict(extrinsics=sheared),
        "intrinsics missing fx": dict(intrinsics={"fy": 1.0, "cx": 0.0, "cy": 0.0}),
        "intrinsics negative fx": dict(intrinsics={**INTRINSICS, "fx": -5.0}),
        "intrinsics not a number": dict(intrinsics={**INTRINSICS, "cx": "centre"}),
        "distortion length": dict(distortion=(0.1, 0.0, 0.0, 0.0)),
        "distortion inf": dict(distortion=(np.inf, 0.0, 0.0, 0.0, 0.0)),
    }


@pytest.mark.parametrize("case", list(_bad_inputs()))
def test_deproject_rejects_bad_input(case):
    arguments = dict(pixel=(1.0, 2.0), depth=1.0, intrinsics=INTRINSICS, extrinsics=np.eye(4), distortion=None)
    arguments.update(_bad_inputs()[case])
    with pytest.raises(ValueError):
        deproject(**arguments)


def test_project_rejects_points_behind_and_undistortion_that_diverges():
    with pytest.raises(ValueError, match="in front of the camera"):
        project((0.0, 0.0, -1.0), INTRINSICS, np.eye(4))
    # Strong barrel distortion: r (1 + k1 r^2 + k2 r^4 + k3 r^6) peaks at 0.587, below the corner's distorted
    # radius 0.65, so no point projects to the corner. OpenCV answers a point anyway; we refuse.
    strong = np.array([-0.249, -0.158, 0.003, 0.0008, -0.162])
    corner = np.zeros((1, 2))
    opencv = cv2.undistortPoints(corner.reshape(1, 1, 2), _camera_matrix(), strong, criteria=CRITERIA).reshape(2)
    assert np.linalg.norm(project(np.append(opencv, 1.0), INTRINSICS, np.eye(4), strong)) > 30  # pixels off
    with pytest.raises(ValueError, match="did not converge"):
        undistort(corner, INTRINSICS, strong)


# ---- the simulator's third-person camera ---------------------------------------------------------------------

THIRD_PERSON = 64


@pytest.fixture(scope="module")
def third_person():
    """Two USB worlds at two of the spatial setting's positions, their 64 px third-person RGB-D views."""
    config = dataclasses.replace(env_preset("cpu"), image_size=TEST_IMAGE, third_person_size=THIRD_PERSON)
    env = registry.load("usb", config, 2, setting="spatial")
    state = jax.jit(Batched(env).reset)(jax.random.split(jax.random.PRNGKey(0), 2))
    return env, jax.device_get(state)


def test_sim_depth_deprojects_onto_the_rendered_surface(third_person):
    """Pixel centres deprojected with the rendered depth lie where MuJoCo's own rays through them (native C,
    an independent reference) first hit a geom: checks the intrinsics' pixel convention, the OpenCV camera
    frame and depth along the optical axis (not along the ray, which differs by 5 % at 20 px off-centre).
    Then the true target point (the port's entrance), projected and deprojected, lands within half a pixel's
    footprint of itself: the depth is read at a pixel's centre, so the error is the depth-pixel quantisation."""
    env, state = third_person
    calibration = env.third_person_calibration()
    intrinsics, extrinsics = calibration["intrinsics"], np.asarray(calibration["extrinsics"])
    data = mujoco.MjData(env.mj_model)
    groups = np.array([1, 1, 1, 0, 0, 0], np.uint8)  # the renderer's enabled geom groups
    targets = np.asarray(state.data.site_xpos[:, env.mj_model.site("target/port_entrance").id], np.float64)
    assert np.linalg.norm(targets[0, :2] - targets[1, :2]) > 0.3  # two different positions
    errors, hits = [], 0
    for world, target in enumerate(targets):
        depth = np.asarray(state.obs["third_depth"][world])
        assert depth.shape == state.obs["third_rgb"][world].shape[:2] == (THIRD_PERSON, THIRD_PERSON)
        data.qpos[:], data.mocap_pos[:] = state.data.qpos[world], state.data.mocap_pos[world]
        data.mocap_quat[:] = state.data.mocap_quat[world]
        mujoco.mj_forward(env.mj_model, data)

        pixel = project(target, intrinsics, extrinsics)
        rows, columns = np.meshgrid(np.arange(0, THIRD_PERSON, 4), np.arange(0, THIRD_PERSON, 4), indexing="ij")
        centres = np.concatenate([np.stack([columns.ravel(), rows.ravel()], 1), np.floor(pixel)[None]]) + 0.5
        rays = np.concatenate([undistort(centres, intrinsics), np.ones((len(centres), 1))], 1) @ extrinsics[:3, :3].T
        for centre, ray in zip(centres, rays):  # a ray with camera-frame z = 1: its length parameter is the depth
            along = mujoco.mj_ray(env.mj_model, data, extrinsics[:3, 3], ray, groups, 1, -1, np.zeros(1, np.int32))
            if along < 0:  # nothing there (above the table's far edge): no valid depth either
                with pytest.raises(ValueError, match="no valid depth"):
                    deproject(centre, depth, intrinsics, extrinsics, window=1)
                continue
            hits += 1
            np.testing.assert_allclose(deproject(centre, depth, intrinsics, extrinsics, window=1),
                                       extrinsics[:3, 3] + along * ray, rtol=0, atol=1e-5)

        found = deproject(pixel, depth, intrinsics, extrinsics, window=3)
        footprint = depth_at(depth, pixel, window=1) / intrinsics["fx"]  # metres a pixel spans at that depth
        errors.append(np.linalg.norm(found - target))
        assert errors[-1] < 0.5 * footprint, (world, errors[-1], footprint)
    assert hits > 0.8 * 2 * len(centres)
    print(f"sim deprojection error at {THIRD_PERSON} px: " + ", ".join(f"{1000 * e:.2f} mm" for e in errors))


# ---- Molmo's answers -----------------------------------------------------------------------------------------

# Answers written in Molmo's pointing format (percent coordinates), not captured from a model run.
ONE_POINT = ' <point x="61.5" y="40.6" alt="USB port">USB port</point>'
TWO_POINTS = ' <points x1="12.0" y1="80.25" x2="90.5" y2="5.0" alt="USB ports">USB ports</points>'
ALT_WITH_BRACKETS = '<point alt="the <USB> port > here" y="50" x="25">the port</point>'
MIXED = 'Here: <point x="10" y="20" alt="a">a</point> and <points x1="30" y1="40" x2="50" y2="60" alt="b">b</points>'


def test_parse_molmo_points():
    assert parse_molmo_points(ONE_POINT, 200, 100) == [pytest.approx((123.0, 40.6))]
    assert parse_molmo_points(TWO_POINTS, 640, 480) == [pytest.approx((76.8, 385.2)), pytest.approx((579.2, 24.0))]
    assert parse_molmo_points(ALT_WITH_BRACKETS, 64, 64) == [(16.0, 32.0)]
    assert parse_molmo_points('<point x="50" y="50" alt="a <point">a</point>', 10, 10) == [(5.0, 5.0)]
    assert parse_molmo_points(MIXED, 100, 100) == [(10, 20), (30, 40), (50, 60)]
    assert parse_molmo_points('<point x="0" y="100">edge</point>', 64, 48) == [(0.0, 48.0)]


MALFORMED = {
    "no point": "There are no USB ports in the image.",
    "empty": "",
    "missing y": '<point x="61.5" alt="USB port">USB port</point>',
    "non-numeric": '<point x="sixty" y="40.6" alt="USB port">USB port</point>',
    "nan": '<point x="nan" y="40.6" alt="USB port">USB port</point>',
    "above 100": '<point x="161.5" y="40.6" alt="USB port">USB port</point>',
    "negative": '<point x="61.5" y="-3" alt="USB port">USB port</point>',
    "unterminated": '<point x="61.5" y="40.6" alt="USB port"',
    "points missing y2": '<points x1="1" y1="2" x2="3" alt="USB ports">USB ports</points>',
    "points skip an index": '<points x1="1" y1="2" x3="3" y3="4" alt="USB ports">USB ports</points>',
    "points without coordinates": '<points alt="USB ports">USB ports</points>',
    "one good one bad": ONE_POINT + '<point x="1" alt="b">b</point>',
}


@pytest.mark.parametrize("case", list(MALFORMED))
def test_parse_molmo_points_rejects_malformed(case):
    with pytest.raises(MolmoParseError) as error:
        parse_molmo_points(MALFORMED[case], 64, 64)
    assert isinstance(error.value, ValueError)
    with pytest.raises(NotFound):
        detection_from_molmo(MALFORMED[case], 64, 64)


def test_parse_molmo_points_rejects_bad_arguments():
    with pytest.raises(MolmoParseError):
        parse_molmo_points(None, 64, 64)
    with pytest.raises(ValueError, match="image size"):
        parse_molmo_points(ONE_POINT, 0, 64)


def test_detection_is_the_first_point():
    assert detection_from_molmo(TWO_POINTS, 640, 480) == Detection(pytest.approx(76.8), pytest.approx(385.2))


def test_prompts_are_pointing_requests():
    assert TARGET_PROMPTS["usb"] == "Point to the USB port."
    assert all(prompt.startswith("Point to the ") for prompt in TARGET_PROMPTS.values())


# ---- the oracle ----------------------------------------------------------------------------------------------

IMAGE = np.zeros((48, 64, 3), np.uint8)


def test_oracle_exact_deterministic_and_a_localiser():
    truth = (20.25, 30.5)
    assert OracleLocaliser(truth).locate(IMAGE, "Point to the USB port.") == Detection(20.25, 30.5)
    noisy = [OracleLocaliser(truth, sigma_px=3.0, outlier_prob=0.2, rng=7) for _ in range(2)]
    first, second = ([oracle.locate(IMAGE, "p") for _ in range(20)] for oracle in noisy)
    assert first == second and len(set(first)) == 20
    assert isinstance(noisy[0], Localiser)
    shared = np.random.default_rng(3)  # one Generator across per-world oracles continues one stream
    a, b = OracleLocaliser(truth, 3.0, rng=shared), OracleLocaliser(truth, 3.0, rng=shared)
    assert a.locate(IMAGE, "p") != b.locate(IMAGE, "p")


def test_oracle_error_statistics():
    truth = np.array([32.0, 24.0])
    oracle = OracleLocaliser(truth, sigma_px=2.0, outlier_prob=0.1, rng=0)
    answers = np.array([[d.u, d.v] for d in (oracle.locate(IMAGE, "p") for _ in range(4000))])
    assert np.all((answers >= 0) & (answers <= [64, 48]))
    offsets = np.linalg.norm(answers - truth, axis=1)
    inliers = offsets < 12.0  # 6 sigma
    # Outliers land anywhere, a few of them near the truth: the far ones are about 0.1 * (1 - 5 % of the image).
    assert abs((~inliers).mean() - 0.1 * 0.94) < 0.015
    np.testing.assert_allclose((answers[inliers] - truth).std(axis=0), 2.0, rtol=0.08)
    np.testing.assert_allclose((answers[inliers] - truth).mean(axis=0), 0.0, atol=0.15)


def test_oracle_clips_to_the_image_and_misses_off_screen_targets():
    oracle = OracleLocaliser((0.5, 47.5), sigma_px=5.0, rng=1)
    answers = [oracle.locate(IMAGE, "p") for _ in range(200)]
    assert all(0 <= d.u <= 64 and 0 <= d.v <= 48 for d in answers)
    with pytest.raises(NotFound, match="outside"):
        OracleLocaliser((70.0, 10.0)).locate(IMAGE, "p")
    with pytest.raises(ValueError, match="rgb"):
        OracleLocaliser((10.0, 10.0)).locate(IMAGE.astype(np.float32), "p")
    with pytest.raises(ValueError, match="prompt"):
        OracleLocaliser((10.0, 10.0)).locate(IMAGE, "")
    with pytest.raises(ValueError, match="outlier_prob"):
        OracleLocaliser((10.0, 10.0), outlier_prob=1.5)


# ---- Molmo through transformers ------------------------------------------------------------------------------

def test_molmo_needs_a_local_checkpoint_and_transformers(tmp_path, monkeypatch):
    with pytest.raises(FileNotFoundError, match="no model directory"):
        MolmoLocaliser(tmp_path / "Molmo-7B-D-0924")
    with pytest.raises(PermissionError, match="trust_remote_code"):  # its code runs only when asked for
        MolmoLocaliser(tmp_path)
    monkeypatch.setitem(sys.modules, "transformers", None)  # as if not installed, whether it is or not
    with pytest.raises(ImportError, match="transformers"):
        MolmoLocaliser(tmp_path, trust_remote_code=True)


# ---- Molmo over HTTP -----------------------------------------------------------------------------------------

REPLIES = {  # path -> (HTTP status, body, delay in seconds)
    "/point": (200, json.dumps({"text": ONE_POINT}), 0.0),
    "/none": (200, json.dumps({"text": "There are no USB ports in the image."}), 0.0),
    "/error": (500, "model crashed", 0.0),
    "/garbage": (200, "<html>not json</html>", 0.0),
    "/no-text": (200, json.dumps({"answer": ONE_POINT}), 0.0),
    "/slow": (200, json.dumps({"text": ONE_POINT}), 1.0),
}


class _Handler(http.server.BaseHTTPRequestHandler):
    def do_POST(self):
        request = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
        self.server.requests[self.path] = request
        status, body, delay = REPLIES[self.path]
        time.sleep(delay)
        try:
            self.send_response(status)
            self.send_header("Content-Type", "application/json")
            self.end_headers()
            self.wfile.write(body.encode())
        except (BrokenPipeError, ConnectionResetError):  # the client gave up (the timeout test)
            pass

    def log_message(self, *args):
        pass


@pytest.fixture(scope="module")
def server():
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), _Handler)
    httpd.requests = {}
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    yield httpd, f"http://127.0.0.1:{httpd.server_address[1]}"
    httpd.shutdown()
    httpd.server_close()


def test_http_localiser_sends_image_and_prompt(server):
    httpd, url = server
    rgb = np.random.default_rng(0).integers(0, 256, (48, 64, 3), dtype=np.uint8)
    detection = MolmoHTTPLocaliser(url + "/point", timeout_s=5).locate(rgb, TARGET_PROMPTS["usb"])
    assert detection == Detection(pytest.approx(0.615 * 64), pytest.approx(0.406 * 48))
    request = httpd.requests["/point"]
    assert request["prompt"] == "Point to the USB port."
    decoded = cv2.imdecode(np.frombuffer(base64.b64decode(request["image"]), np.uint8), cv2.IMREAD_COLOR)
    np.testing.assert_array_equal(decoded[..., ::-1], rgb)  # lossless, and RGB (not OpenCV's BGR) on the wire


@pytest.mark.parametrize("path, error, match", [
    ("/none", NotFound, "no point"),
    ("/error", LocaliserError, "HTTP 500"),
    ("/garbage", LocaliserError, "not JSON"),
    ("/no-text", LocaliserError, "'text'"),
    ("/slow", LocaliserError, "within 0.2 s"),
])
def test_http_localiser_failures(server, path, error, match):
    _, url = server
    with pytest.raises(error, match=match):
        MolmoHTTPLocaliser(url + path, timeout_s=0.2).locate(IMAGE, "Point to the USB port.")


def test_http_localiser_unreachable_and_bad_url():
    with socket.socket() as probe:  # a local port that nothing listens on: bound, then released
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    with pytest.raises(LocaliserError, match="no answer"):
        MolmoHTTPLocaliser(f"http://127.0.0.1:{port}/point", timeout_s=1).locate(IMAGE, "p")
    with pytest.raises(ValueError, match="http"):
        MolmoHTTPLocaliser("ftp://example.org/molmo")
