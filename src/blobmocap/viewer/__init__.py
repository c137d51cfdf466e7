"""The browser viewer (the seed's RRM display, METHOD.md §6): a small web server that
streams the pose and the ball over a WebSocket to a three.js page (``viewer/server.py``,
``viewer/static/``)."""
