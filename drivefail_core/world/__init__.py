"""The embedded world: simulated drives on real OpenStreetMap streets, seen by a rendered camera.

``network`` (OSM extract → projected, cached road network and scenery), ``driver`` (routes and the
human driver), ``camera`` (the front-camera renderer), ``generate`` (dataset writer). The public
entry point is :func:`generate_dataset` (``drivefail generate``).

Map data © OpenStreetMap contributors (ODbL).
"""
from .generate import generate_dataset

__all__ = ["generate_dataset"]
