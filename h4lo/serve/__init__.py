"""The survey workbench: ``h4lo serve WORKSPACE``, a local web app over a folder of sessions.

``app`` (routes), ``security`` (loopback, token, origin, path confinement), ``views`` (what the
session page draws), ``workspace`` (the front page), ``jobs`` (pipeline runs with live progress);
``static/`` holds the page's JS modules and CSS and the vendored Leaflet (BSD-2-Clause, its
LICENSE beside it).
"""
