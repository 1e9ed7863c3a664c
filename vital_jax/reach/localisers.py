"""Localisers: find the object of interest in a third-person RGB image from a natural-language prompt.

The paper's reaching phase asks Molmo to point at the target in an external RGB-D view; the point is then
deprojected with the depth and the calibration (`camera.deproject`). A localiser answers a `Detection` in
pixels (u, v) = (column, row), pixel (row i, column j) covering [j, j+1) x [i, i+1), or raises `NotFound`.

- `OracleLocaliser`: the simulator's true target pixel with VLM-like errors (Gaussian noise, outliers).
- `MolmoLocaliser`: Molmo through Hugging Face `transformers` (optional; from a local checkpoint only).
- `MolmoHTTPLocaliser`: a Molmo-compatible server over HTTP (standard library only).
- `parse_molmo_points`: Molmo's `<point>` / `<points>` answers to pixels.
"""

from __future__ import annotations

import base64
import dataclasses
import json
import re
import urllib.error
import urllib.parse
import urllib.request
from pathlib import Path
from typing import Protocol, runtime_checkable

import cv2
import numpy as np


@dataclasses.dataclass(frozen=True)
class Detection:
    """Where a localiser found the target: (u, v) in pixels of the image it was given; `confidence` in
    [0, 1], or None for localisers that give no score (Molmo answers a point, not a probability)."""

    u: float
    v: float
    confidence: float | None = None


class NotFound(LookupError):
    """The localiser did not find the target (it answered no point, or the target is out of view)."""


class MolmoParseError(ValueError):
    """A Molmo answer holds no point, or a malformed one."""


class LocaliserError(RuntimeError):
    """A localiser could not answer at all (a server that is down, times out, or answers garbage)."""


@runtime_checkable
class Localiser(Protocol):
    def locate(self, rgb: np.ndarray, prompt: str) -> Detection:
        """Finds `prompt`'s object in `rgb`, uint8 (H, W, 3); returns its pixel or raises NotFound."""
        ...


def check_rgb(rgb: np.ndarray) -> tuple[int, int]:
    """(height, width) of a uint8 (H, W, 3) image; ValueError otherwise."""
    if not isinstance(rgb, np.ndarray) or rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        shape = getattr(rgb, "shape", None)
        raise ValueError(f"rgb must be a uint8 numpy array of shape (H, W, 3), got {type(rgb).__name__} "
                         f"{getattr(rgb, 'dtype', '')} {shape}")
    if rgb.shape[0] == 0 or rgb.shape[1] == 0:
        raise ValueError(f"rgb is empty: shape {rgb.shape}")
    return rgb.shape[0], rgb.shape[1]


def check_prompt(prompt: str) -> str:
    """`prompt`, checked to be a non-empty string; ValueError otherwise."""
    if not isinstance(prompt, str) or not prompt.strip():
        raise ValueError(f"prompt must be a non-empty string, got {prompt!r}")
    return prompt


# ---- Molmo's answers ------------------------------------------------------------------------------------------

# An opening tag whose attribute values may hold any character but a quote (alt text can hold "<" or ">").
_TAG = re.compile(r'<(points|point)\b((?:[^<>"]|"[^"]*")*)>')
_OPENING = re.compile(r"<points?\b")
_ATTRIBUTE = re.compile(r'([A-Za-z_][\w-]*)\s*=\s*"([^"]*)"')
_INDEXED = re.compile(r"([xy])(\d+)")


def _percent(attributes: dict[str, str], key: str, tag: str) -> float:
    if key not in attributes:
        raise MolmoParseError(f"Molmo answer: {tag} has no {key!r} coordinate")
    text = attributes[key]
    try:
        value = float(text)
    except ValueError:
        raise MolmoParseError(f"Molmo answer: {tag} has a non-numeric {key}={text!r}") from None
    if not np.isfinite(value) or not 0.0 <= value <= 100.0:
        raise MolmoParseError(f"Molmo answer: {tag} has {key}={text!r}, outside 0-100 (percent of the image)")
    return value


def parse_molmo_points(text: str, width: int, height: int) -> list[tuple[float, float]]:
    """The points of a Molmo answer, in pixels of a `width` x `height` image, in the order given.

    Molmo points with `<point x="61.5" y="40.6" alt="...">...</point>` or, for several objects,
    `<points x1="..." y1="..." x2="..." y2="..." alt="...">...</points>`; coordinates are percent of the
    image width and height (0-100), so u = x / 100 * width and v = y / 100 * height.

    Raises:
      MolmoParseError (a ValueError): no point at all, or any malformed one (an unterminated tag, a missing
        or non-numeric coordinate, one outside 0-100) — one bad point fails the whole answer rather than
        being dropped.
    """
    if not isinstance(text, str):
        raise MolmoParseError(f"Molmo answer must be text, got {type(text).__name__}")
    if not all(isinstance(n, (int, np.integer)) and n > 0 for n in (width, height)):
        raise ValueError(f"image size must be positive integers, got width={width!r}, height={height!r}")
    tags = list(_TAG.finditer(text))
    if _OPENING.search(_TAG.sub("", text)):  # an opening left over once the whole tags are taken out
        raise MolmoParseError(f"Molmo answer has an unterminated <point> tag: {text!r}")
    if not tags:
        raise MolmoParseError(f"Molmo answer holds no point: {text!r}")
    points = []
    for tag in tags:
        kind, attributes = tag.group(1), dict(_ATTRIBUTE.findall(tag.group(2)))
        if kind == "point":
            pairs = [(_percent(attributes, "x", "<point>"), _percent(attributes, "y", "<point>"))]
        else:
            indices = sorted({int(m.group(2)) for key in attributes if (m := _INDEXED.fullmatch(key))})
            if not indices:
                raise MolmoParseError(f"Molmo answer: <points> has no x1/y1 coordinates: {tag.group(0)!r}")
            if indices != list(range(1, len(indices) + 1)):
                raise MolmoParseError(f"Molmo answer: <points> indices are not 1..n: {indices}")
            pairs = [(_percent(attributes, f"x{i}", "<points>"), _percent(attributes, f"y{i}", "<points>"))
                     for i in indices]
        points.extend((x / 100.0 * width, y / 100.0 * height) for x, y in pairs)
    return points


def detection_from_molmo(text: str, width: int, height: int) -> Detection:
    """The first point of a Molmo answer as a Detection; NotFound (from the MolmoParseError) if it has none.

    The first point, not a mean: for two candidate objects the mean lies between them, on neither."""
    try:
        u, v = parse_molmo_points(text, width, height)[0]
    except MolmoParseError as error:
        raise NotFound(str(error)) from error
    return Detection(u, v)


# ---- implementations ------------------------------------------------------------------------------------------

class OracleLocaliser:
    """The simulator's true target pixel, with the errors a VLM makes.

    Each call answers the true pixel plus Gaussian noise of `sigma_px` pixels per axis or, with probability
    `outlier_prob`, a pixel drawn uniformly anywhere in the image; answers are kept inside the image (a VLM
    points at percent 0-100). A true pixel outside the image raises NotFound. Deterministic given `rng`
    (a seed or a numpy Generator; share one Generator across the per-world oracles of an evaluation).

    Args:
      true_pixel: (u, v) in pixels, e.g. `camera.project(target_point, **calibration)`.
      sigma_px: standard deviation of the pixel noise, pixels.
      outlier_prob: probability of an outlier, in [0, 1].
    """

    def __init__(self, true_pixel, sigma_px: float = 0.0, outlier_prob: float = 0.0,
                 rng: int | np.random.Generator = 0):
        true_pixel = np.asarray(true_pixel, dtype=np.float64)
        if true_pixel.shape != (2,) or not np.all(np.isfinite(true_pixel)):
            raise ValueError(f"true_pixel must be a finite (u, v), got {true_pixel.tolist()}")
        if not np.isfinite(sigma_px) or sigma_px < 0:
            raise ValueError(f"sigma_px must be >= 0 pixels, got {sigma_px}")
        if not 0.0 <= outlier_prob <= 1.0:
            raise ValueError(f"outlier_prob must be in [0, 1], got {outlier_prob}")
        self.true_pixel, self.sigma_px, self.outlier_prob = true_pixel, float(sigma_px), float(outlier_prob)
        self.rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)

    def locate(self, rgb: np.ndarray, prompt: str) -> Detection:
        height, width = check_rgb(rgb)
        check_prompt(prompt)
        u, v = self.true_pixel
        if not (0.0 <= u <= width and 0.0 <= v <= height):
            raise NotFound(f"the target's pixel ({u:.1f}, {v:.1f}) is outside the {width}x{height} image")
        # Draw both branches' numbers every call so the stream does not depend on which branch was taken.
        outlier = self.rng.random() < self.outlier_prob
        anywhere = self.rng.uniform([0.0, 0.0], [width, height])
        noisy = self.true_pixel + self.sigma_px * self.rng.standard_normal(2)
        u, v = anywhere if outlier else np.clip(noisy, 0.0, [width, height])
        return Detection(float(u), float(v))


class MolmoLocaliser:
    """Molmo (the 0924 checkpoints, e.g. Molmo-7B-D) through Hugging Face `transformers`, run locally.

    `transformers` (with torch) is an optional extra, imported here; nothing is downloaded: the checkpoint
    must already be in `model_path` (`local_files_only=True`). Molmo ships its model code with the
    checkpoint, so loading runs that code (`trust_remote_code=True`): only with `trust_remote_code=True`
    here too (`--molmo-trust-remote-code` on the command line), for a checkpoint you trust.

    Args:
      model_path: a directory holding the checkpoint (config, weights, processor and model code).
      trust_remote_code: run the checkpoint's own Python code, which Molmo needs; False refuses to load.
      device_map: passed to `from_pretrained` ("auto" needs `accelerate`; or e.g. "cuda:0", "cpu").
      max_new_tokens: the longest answer generated, tokens.
    """

    def __init__(self, model_path: str | Path, device_map: str = "auto", max_new_tokens: int = 200,
                 trust_remote_code: bool = False):
        path = Path(model_path).expanduser()
        if not path.is_dir():
            raise FileNotFoundError(f"MolmoLocaliser: no model directory at {path} (nothing is downloaded at run "
                                    "time: put the checkpoint there first)")
        if not trust_remote_code:
            raise PermissionError(f"MolmoLocaliser: {path} loads with the checkpoint's own Python code, which runs "
                                  "with your permissions; pass trust_remote_code=True (--molmo-trust-remote-code) "
                                  "only for a checkpoint you trust")
        try:
            import transformers
        except ImportError as error:
            raise ImportError("MolmoLocaliser needs the optional packages `transformers` and `torch` "
                              "(pip install transformers torch einops accelerate)") from error
        options = {"trust_remote_code": True, "local_files_only": True, "torch_dtype": "auto",
                   "device_map": device_map}
        self._processor = transformers.AutoProcessor.from_pretrained(str(path), **options)
        self._model = transformers.AutoModelForCausalLM.from_pretrained(str(path), **options)
        self._generation = transformers.GenerationConfig(max_new_tokens=max_new_tokens,
                                                         stop_strings="<|endoftext|>")

    def answer(self, rgb: np.ndarray, prompt: str) -> str:
        """Molmo's text answer to `prompt` about `rgb`, uint8 (H, W, 3)."""
        from PIL import Image  # a dependency of transformers' image processors

        check_rgb(rgb)
        inputs = self._processor.process(images=[Image.fromarray(rgb)], text=check_prompt(prompt))
        inputs = {name: value.to(self._model.device).unsqueeze(0) for name, value in inputs.items()}
        output = self._model.generate_from_batch(inputs, self._generation, tokenizer=self._processor.tokenizer)
        answer_tokens = output[0, inputs["input_ids"].size(1):]
        return self._processor.tokenizer.decode(answer_tokens, skip_special_tokens=True)

    def locate(self, rgb: np.ndarray, prompt: str) -> Detection:
        height, width = check_rgb(rgb)
        return detection_from_molmo(self.answer(rgb, prompt), width, height)


class MolmoHTTPLocaliser:
    """A Molmo-compatible server over HTTP.

    The request is a POST of JSON `{"prompt": str, "image": base64 PNG of the RGB image}`; the server
    answers JSON `{"text": Molmo's answer}`, parsed with `parse_molmo_points`.

    Args:
      url: the endpoint, http:// or https://.
      timeout_s: seconds to wait for the connection and for the answer.
    """

    def __init__(self, url: str, timeout_s: float = 30.0):
        if urllib.parse.urlparse(url).scheme not in ("http", "https"):
            raise ValueError(f"MolmoHTTPLocaliser: url must be http:// or https://, got {url!r}")
        if not timeout_s > 0:
            raise ValueError(f"MolmoHTTPLocaliser: timeout_s must be > 0 seconds, got {timeout_s}")
        self.url, self.timeout_s = url, float(timeout_s)

    def answer(self, rgb: np.ndarray, prompt: str) -> str:
        """The server's text answer to `prompt` about `rgb`, uint8 (H, W, 3); LocaliserError if none."""
        check_rgb(rgb)
        ok, png = cv2.imencode(".png", np.ascontiguousarray(rgb[..., ::-1]))  # OpenCV encodes BGR
        if not ok:
            raise LocaliserError("could not encode the image as PNG")
        body = json.dumps({"prompt": check_prompt(prompt), "image": base64.b64encode(png.tobytes()).decode()})
        request = urllib.request.Request(self.url, data=body.encode(), method="POST",
                                         headers={"Content-Type": "application/json"})
        try:
            with urllib.request.urlopen(request, timeout=self.timeout_s) as response:
                raw = response.read()
        except urllib.error.HTTPError as error:
            raise LocaliserError(f"{self.url} answered HTTP {error.code}: {error.read()[:200]!r}") from error
        except (urllib.error.URLError, TimeoutError, ConnectionError) as error:
            raise LocaliserError(f"no answer from {self.url} within {self.timeout_s} s: {error}") from error
        try:
            payload = json.loads(raw)
        except (json.JSONDecodeError, UnicodeDecodeError) as error:
            raise LocaliserError(f"{self.url} answered something that is not JSON: {raw[:200]!r}") from error
        if not isinstance(payload, dict) or not isinstance(payload.get("text"), str):
            raise LocaliserError(f"{self.url} answered JSON without a 'text' string: {raw[:200]!r}")
        return payload["text"]

    def locate(self, rgb: np.ndarray, prompt: str) -> Detection:
        height, width = check_rgb(rgb)
        return detection_from_molmo(self.answer(rgb, prompt), width, height)
