"""Real fields: WGS-84 boundaries brought into the mission's local ENU frame.

The boundaries are drawn in GeoJSON, KML or QGroundControl .plan and converted with a
maintained geodesy library (pymap3d), with holes (no-fly / no-spray zones) and point obstacles
(trees with a radius).

``companion.fields.readers`` parses the files into WGS-84 features, ``companion.fields.geodesy``
converts and bounds the conversion error, ``companion.fields.import_field`` validates the
result and names the file and feature in every error.
"""

from companion.fields.import_field import FieldImport, import_field

__all__ = ["FieldImport", "import_field"]
