"""Version ``v2`` of the synthetic route ("street"): a stand-in with the properties of real cross-sensor passes.

Version ``v1`` (:class:`~domadapt_place.synthetic.RouteWorld`) lines a street with crops of scikit-image's
photographs: every few metres look unlike every other, both passes see nearly the same view and the thermal-like
image is a function of the RGB texture, so raw descriptors find it far easier than KAIST. This world is built
from what real streets and real cross-sensor passes have instead:

* **Repeated structure.** The facade is a row of blocks: terraces of several identical houses (a house design
  drawn from a small pool that the whole route shares, ``design_pool``), shops, offices and gardens. In front of
  it stand trees and lamp posts at regular spacing and parked cars of a few models; the road has lane markings
  and parking bays, the pavement slabs. A house differs from its neighbours only in its door, its curtains and
  perhaps a painted sign or poster (scikit-image's photographs: painted detail).
* **Three depths.** The facade plane, the curb objects' plane ``_SETBACK`` metres in front of it, and the ground
  plane (road, parking strip, curb, pavement): views from two lanes see the layers shift against each other.
* **Two drives.** The reference pass drives the lane nearest the facade at the nominal camera height; the query
  pass drives ``query_lane`` metres further out, its camera ``query_height`` metres higher and turned
  ``query_yaw`` degrees, at its own speed (``query_spacing``). Both have per-frame jitter.
* **Two times of day.** The RGB reference is captured by day, with sun shadows of eaves and trees on the facade;
  the thermal queries after sunset. Parked cars and people change between the passes.
* **Thermal from materials, not from the RGB image.** Each surface has a night-time temperature from its
  material: the sky coldest, glass reflecting it (cold, with warmer frames), vegetation and roofs cold (they
  radiate to the sky), walls warm after sunset (by material and by how much each house is heated), asphalt
  warmer than the pavement, people, car engines, tyres and lamp heads hot. Paint, posters and shadows do not
  exist in it; road paint is faint.
* **A thermal sensor.** Rendered at ``thermal_scale`` of the image size with supersampling, the optics' blur,
  automatic gain from each frame's 1st and 99th percentiles, smoothed over frames (``agc_lag``: a hot car in view
  darkens the next frames too), vignetting, a fixed column pattern and temporal noise; then written at the image
  size as 16-bit counts (:data:`~domadapt_place.synthetic.THERMAL_COUNTS`). The RGB camera has auto exposure,
  vignetting, a little blur and noise.

The camera model, the route's shape and the poses are :class:`~domadapt_place.synthetic.RouteWorld`'s (a
side-looking camera, pitched up ``_PITCH`` degrees); this module's :class:`StreetWorld` adds the scene and the
renderers, whose parts are its siblings: ``street_layout`` (the street's distances and the materials'
temperatures), ``street_facade``, ``street_curb`` (curb objects and the ground), ``street_camera`` (rays to the
three planes), ``street_rgb`` (day and the appearance conditions) and ``street_thermal`` (the sensor). Every
random draw comes from the world's seed, so a route is the same on every machine.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from .route_imaging import _photos, _resize
from .route_world import RouteWorld
from .street_camera import StreetCamera
from .street_curb import StreetCurb
from .street_facade import StreetFacade
from .street_layout import _FACADE, _H0, _MARGIN, _SUPER, _TOP
from .street_rgb import StreetRGB
from .street_thermal import StreetThermal

__all__ = ["StreetWorld", "StreetOptions"]


@dataclass(frozen=True)
class StreetOptions:
    """What a :class:`StreetWorld` takes beyond the route's length and image size (the source's options)."""

    design_pool: int = 4
    query_lane: float = 3.2
    query_height: float = 0.3
    query_yaw: float = 6.0
    thermal_scale: float = 0.35
    agc_lag: float = 0.7


class StreetWorld(StreetFacade, StreetCurb, StreetCamera, StreetRGB, StreetThermal, RouteWorld):
    """The street of version ``v2``: facade, curb objects and ground, by day (RGB) and at night (thermal).

    Args:
        seed: the world's seed.
        route_length: metres.
        image_size: (height, width) of a view in pixels.
        options: the scene's and the drives' parameters.
    """

    def __init__(self, seed: int, route_length: float, image_size: tuple[int, int],
                 options: StreetOptions = StreetOptions()):
        self.seed = seed
        self.options = options
        self.length = float(route_length)
        self.height, self.width = image_size
        self.tan_half = math.tan(math.radians(70.0) / 2)
        self.ppm = _SUPER * self.width / (2 * self.tan_half * _FACADE)
        self.x0 = -_MARGIN
        self.strip_w = int(math.ceil((self.length + 2 * _MARGIN) * self.ppm))
        self.strip_h = int(math.ceil((_TOP + 0.5) * self.ppm))
        self.y_up = (_TOP - _H0) - (np.arange(self.strip_h) + 0.5) / self.ppm   # metres above the camera, per row
        self.x_m = self.x0 + (np.arange(self.strip_w) + 0.5) / self.ppm        # metres along the route, per column
        rng = np.random.default_rng(np.random.SeedSequence([seed, 7101]))
        self._make_route(rng)
        *photos, gravel = _photos()
        self._gravel = torch.from_numpy((gravel - gravel.mean()) / (gravel.std() + 1e-6))[None, None]
        self._photos_small = [_resize(p, 96, max(8, int(p.shape[1] * 96 / p.shape[0]))) for p in photos]
        self._noise = self._noise_field(rng)
        self._facade(rng)
        self._curb_objects(rng)
        self.column_pattern = rng.normal(0.0, 0.012, size=self._sensor_size()[1]).astype(np.float32)
        self.vignette = self._vignette()
