"""``ecnn serve``: the grasp service. The models load once; ``POST /grasps`` takes the images
and files of ``ecnn predict`` as a multipart form and returns the ``predict --json`` document
(``?explain=true``: with the experts' opinions, the gate's weights and maps); ``/`` is the
inspector page that draws it."""

from ecnn.serve.app import ServeSettings, create_app

__all__ = ["ServeSettings", "create_app"]
