"""Operator view: the planned lanes and the field as QGroundControl ``.plan`` files and GeoJSON.

The ``.plan`` files hold survey + geofence, so that the plan can be checked on a map before
flight (``companion plan MISSION --out DIR``).
"""

from companion.export.plan_files import geojson_plan, qgc_plan, vehicle_tracks, write_plan_files

__all__ = ["geojson_plan", "qgc_plan", "vehicle_tracks", "write_plan_files"]
