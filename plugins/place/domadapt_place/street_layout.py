"""The street's layout across and along the route (version ``v2``): how far the reference lane, the curb objects,
the curb and the lanes lie from the facade, how high the cameras are and where they look, how far the strips
reach, and the night-time temperature of every material the street is built of."""

from __future__ import annotations

_H0 = 1.6          # the reference camera's height above the ground, metres
_FACADE = 7.0      # metres from the reference lane's centre to the facade
_SETBACK = 2.3     # trees, posts and parked cars stand this far in front of the facade
_CURB = 2.4        # the pavement's width (facade to curb)
_LANE = 3.2        # lane width; the reference lane is centred _FACADE from the facade
_TOP = 13.0        # the strips reach this many metres above the ground
_PITCH = 6.0       # the cameras look this many degrees above the horizontal
_MARGIN = 15.0     # metres of street before the route's start and after its end
_SUPER = 1.5       # strip pixels per view pixel at the nominal distance

# Night-time temperatures, in the scene's relative units (the sensor's gain maps each frame to its counts).
_T = {"sky": 0.02, "glass": 0.2, "frame": 0.5, "brick": 0.52, "render": 0.46, "wood": 0.42, "concrete": 0.5,
      "door": 0.56, "roof": 0.24, "leaves": 0.3, "trunk": 0.4, "hedge": 0.31, "post": 0.36, "lamp": 0.95,
      "asphalt": 0.58, "pavement": 0.5, "curb": 0.47, "paint": 0.55, "car": 0.38, "car_glass": 0.18, "tyre": 0.72,
      "engine": 0.92, "person": 0.86}
