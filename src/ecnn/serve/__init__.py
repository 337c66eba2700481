"""``ecnn serve``: the grasp service. The models load once; ``POST /grasps`` takes the images
and files of ``ecnn predict`` as a multipart form and returns the ``predict --json`` document."""

from ecnn.serve.app import ServeSettings, create_app

__all__ = ["ServeSettings", "create_app"]
