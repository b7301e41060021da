"""The embedded world: simulated drives on real OpenStreetMap streets, seen by a rendered camera.

``network`` (OSM extract → projected, cached road network and scenery), ``regions`` (the areas
each split drives in), ``driver`` (routes and the human driver), ``hazards`` (what the human
meets, and what the camera shows of it first), ``conditions`` (light and weather), ``recording``
(the CAN log), ``camera`` (the front-camera renderer), ``generate`` (dataset writer). The public
entry points are :func:`generate_dataset` (``drivefail generate``) and :func:`simulate_dataset`
(the same signals without rendering).

Map data © OpenStreetMap contributors (ODbL).
"""
from .generate import generate_dataset, simulate_dataset

__all__ = ["generate_dataset", "simulate_dataset"]
