"""Camera models behind one interface (:class:`pipeline.cameras.model.CameraModel`): the OpenCV pinhole,
JPL's CAHV/CAHVOR/CAHVORE, and the factory that picks one for a config entry.

May import: ``pipeline.errors``, ``pipeline.geometry``.
"""
