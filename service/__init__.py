"""The planning service on Zenoh: a node (:mod:`~ffplan.service.server`, ``ffplan serve``) and a
client (:mod:`~ffplan.service.client`, ``ffplan query``) speaking :mod:`~ffplan.service.protocol`."""

__all__: list[str] = []
