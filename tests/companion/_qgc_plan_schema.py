"""What QGroundControl checks when it opens a ``.plan`` file, as a validator for the tests.

Transcribed (not copied) from the key lists of QGroundControl's loaders (mavlink/qgroundcontrol,
``src/MissionManager``): PlanMasterController (fileType "Plan", version 1, mission, geoFence,
rallyPoints), MissionController::_loadJsonMissionFileV2 (version 2; plannedHomePosition,
items, firmwareType required; vehicleType, cruiseSpeed, hoverSpeed, globalPlanAltitudeMode
optional numbers), MissionItem::load (type "SimpleItem", frame, command, params: 7 numbers or
null, autoContinue bool, doJumpId), SurveyComplexItem::_loadV4V5 (version 5: type,
complexItemType "survey", entryLocation, angle, splitConcavePolygons; polygon),
TransectStyleComplexItem::_load (version 2: TurnAroundDistance, CameraTriggerInTurnAround,
HoverAndCapture, Refly90Degrees, CameraCalc, VisualTransectPoints, Items, CameraShots),
CameraCalc::load (version 2: CameraName, AdjustedFootprintSide, AdjustedFootprintFrontal,
DistanceToSurface, DistanceMode; more keys for a real camera), GeoFenceController::load
(version 2: circles, polygons), QGCFencePolygon / QGCFenceCircle (version 1, inclusion;
polygon; circle.center, circle.radius), RallyPointController (version 2, points).  Qt's
``QJsonValue::Double`` is any JSON number; ``Bool`` is only true / false.
"""

from __future__ import annotations

from typing import Any

MANUAL = "Manual (no camera specs)"


class _V:
    def __init__(self) -> None:
        self.errors: list[str] = []

    def keys(self, obj: Any, where: str, spec: dict[str, tuple[str, bool]]) -> bool:
        """JsonHelper::validateKeys: required keys present, present keys of the right type."""
        if not isinstance(obj, dict):
            self.errors.append(f"{where}: not an object")
            return False
        ok = True
        for key, (kind, required) in spec.items():
            if key not in obj:
                if required:
                    self.errors.append(f"{where}: required key {key!r} missing")
                    ok = False
                continue
            v = obj[key]
            good = {"double": isinstance(v, (int, float)) and not isinstance(v, bool),
                    "bool": isinstance(v, bool), "string": isinstance(v, str),
                    "array": isinstance(v, list), "object": isinstance(v, dict)}[kind]
            if not good:
                self.errors.append(f"{where}: {key!r} must be {kind} (got {type(v).__name__})")
                ok = False
        return ok

    def version(self, obj: dict, where: str, *allowed: int) -> None:
        if obj.get("version") not in allowed:
            self.errors.append(f"{where}: version {obj.get('version')!r} not in {allowed}")

    def coord(self, c: Any, where: str, altitude: bool = False) -> None:
        """JsonHelper::loadGeoCoordinate: [lat, lon(, alt)] numbers in range."""
        n = 3 if altitude else 2
        if not isinstance(c, list) or len(c) not in (2, 3) or (altitude and len(c) != 3) \
                or not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                           for x in c[:n]):
            self.errors.append(f"{where}: coordinate must be [lat, lon{', alt' * altitude}]")
            return
        if not (-90 <= c[0] <= 90 and -180 <= c[1] <= 180):
            self.errors.append(f"{where}: coordinate {c} out of range")

    def polygon(self, arr: Any, where: str) -> None:
        """QGCMapPolygon::loadFromJson (at least 3 vertices for a valid polygon)."""
        if not isinstance(arr, list) or len(arr) < 3:
            self.errors.append(f"{where}: polygon needs at least 3 vertices")
            return
        for k, c in enumerate(arr):
            self.coord(c, f"{where}[{k}]")

    def simple_item(self, it: Any, where: str) -> None:
        if not self.keys(it, where, {"type": ("string", True), "frame": ("double", True),
                                     "command": ("double", True), "params": ("array", True),
                                     "autoContinue": ("bool", True),
                                     "doJumpId": ("double", False)}):
            return
        if it["type"] != "SimpleItem":
            self.errors.append(f"{where}: type {it['type']!r} is not SimpleItem")
        p = it["params"]
        if len(p) != 7 or not all(x is None or (isinstance(x, (int, float)) and
                                                not isinstance(x, bool)) for x in p):
            self.errors.append(f"{where}: params must be 7 numbers (null for NaN)")
        if "Altitude" in it:
            self.keys(it, where, {"Altitude": ("double", True), "AltitudeMode": ("double", True)})

    def camera_calc(self, cc: Any, where: str) -> None:
        if not self.keys(cc, where, {"CameraName": ("string", True),
                                     "AdjustedFootprintSide": ("double", True),
                                     "AdjustedFootprintFrontal": ("double", True),
                                     "DistanceToSurface": ("double", True),
                                     "DistanceMode": ("double", True)}):
            return
        self.version(cc, where, 2)
        if cc["CameraName"] != MANUAL:
            self.keys(cc, where, {"ValueSetIsDistance": ("bool", True),
                                  "ImageDensity": ("double", True),
                                  "FrontalOverlap": ("double", True),
                                  "SideOverlap": ("double", True)})

    def survey(self, it: dict, where: str) -> None:
        if not self.keys(it, where, {"type": ("string", True), "complexItemType": ("string", True),
                                     "entryLocation": ("double", True), "angle": ("double", True),
                                     "flyAlternateTransects": ("bool", False),
                                     "splitConcavePolygons": ("bool", True),
                                     "polygon": ("array", True),
                                     "TransectStyleComplexItem": ("object", True)}):
            return
        self.version(it, where, 5)
        if it["type"] != "ComplexItem" or it["complexItemType"] != "survey":
            self.errors.append(f"{where}: not a survey complex item")
        self.polygon(it["polygon"], f"{where}.polygon")
        ts = it["TransectStyleComplexItem"]
        tw = f"{where}.TransectStyleComplexItem"
        if not self.keys(ts, tw, {"version": ("double", True),
                                  "TurnAroundDistance": ("double", True),
                                  "CameraTriggerInTurnAround": ("bool", True),
                                  "HoverAndCapture": ("bool", True),
                                  "Refly90Degrees": ("bool", True),
                                  "CameraCalc": ("object", True),
                                  "VisualTransectPoints": ("array", True),
                                  "Items": ("array", True), "CameraShots": ("double", True)}):
            return
        self.version(ts, tw, 2)
        self.camera_calc(ts["CameraCalc"], f"{tw}.CameraCalc")
        for k, c in enumerate(ts["VisualTransectPoints"]):
            self.coord(c, f"{tw}.VisualTransectPoints[{k}]")
        for k, sub in enumerate(ts["Items"]):
            self.simple_item(sub, f"{tw}.Items[{k}]")

    def mission(self, m: Any) -> None:
        if not self.keys(m, "mission", {"version": ("double", True),
                                        "plannedHomePosition": ("array", True),
                                        "items": ("array", True),
                                        "firmwareType": ("double", True),
                                        "vehicleType": ("double", False),
                                        "cruiseSpeed": ("double", False),
                                        "hoverSpeed": ("double", False),
                                        "globalPlanAltitudeMode": ("double", False)}):
            return
        self.version(m, "mission", 2)
        self.coord(m["plannedHomePosition"], "mission.plannedHomePosition", altitude=True)
        if not m["items"]:
            self.errors.append("mission.items: a plan must hold at least one item")
        for k, it in enumerate(m["items"]):
            where = f"mission.items[{k}]"
            if isinstance(it, dict) and it.get("type") == "ComplexItem":
                if it.get("complexItemType") == "survey":
                    self.survey(it, where)
                else:
                    self.errors.append(f"{where}: unexpected complex item")
            else:
                self.simple_item(it, where)

    def geofence(self, g: Any) -> None:
        if not self.keys(g, "geoFence", {"version": ("double", True), "circles": ("array", True),
                                         "polygons": ("array", True)}):
            return
        self.version(g, "geoFence", 2)
        for k, p in enumerate(g["polygons"]):
            where = f"geoFence.polygons[{k}]"
            if self.keys(p, where, {"version": ("double", True), "inclusion": ("bool", True),
                                    "polygon": ("array", True)}):
                self.version(p, where, 1)
                self.polygon(p["polygon"], f"{where}.polygon")
        for k, c in enumerate(g["circles"]):
            where = f"geoFence.circles[{k}]"
            if self.keys(c, where, {"version": ("double", True), "inclusion": ("bool", True),
                                    "circle": ("object", True)}):
                self.version(c, where, 1)
                if self.keys(c["circle"], f"{where}.circle", {"center": ("array", True),
                                                             "radius": ("double", True)}):
                    self.coord(c["circle"]["center"], f"{where}.circle.center")


def validate_plan(doc: Any) -> list[str]:
    """Everything QGroundControl's loaders would refuse in ``doc`` (empty: it opens)."""
    v = _V()
    if not v.keys(doc, "plan", {"fileType": ("string", True), "version": ("double", True),
                                "groundStation": ("string", False),
                                "mission": ("object", True), "geoFence": ("object", False),
                                "rallyPoints": ("object", False)}):
        return v.errors
    if doc["fileType"] != "Plan":
        v.errors.append(f"plan: fileType {doc['fileType']!r} is not 'Plan'")
    v.version(doc, "plan", 1)
    v.mission(doc["mission"])
    if "geoFence" in doc:
        v.geofence(doc["geoFence"])
    if "rallyPoints" in doc and v.keys(doc["rallyPoints"], "rallyPoints",
                                       {"version": ("double", True),
                                        "points": ("array", True)}):
        v.version(doc["rallyPoints"], "rallyPoints", 2)
    return v.errors
