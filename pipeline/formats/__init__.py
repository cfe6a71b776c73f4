"""File formats of the field, each behind one module: GeoTIFF (rasterio), PDS3 labels (pvl), SPICE kernels
(spiceypy), SIFT features and matching (the one pycolmap adapter).

May import: ``pipeline.errors``, ``files``, ``geometry``, ``rover``.
"""
