"""The optimal-control problem: structure, terms, transcription and solve.

* :mod:`.structure`: :class:`~.structure.OCPStructure`, the time, the parameter layout and
  :func:`~.structure.build_ocp` (the OCP of one request);
* :mod:`.blocks`: the robot's symbolic kinematics / dynamics (CasADi twin) and their cache;
* :mod:`.terms`: the registry of cost, constraint and bound terms (families in
  :mod:`.cost_terms`, :mod:`.dynamics_terms`, :mod:`.path_terms`, :mod:`.boundary_terms`;
  the interface in :mod:`.term`; the link-obstacle distances in :mod:`.segment_distance`, the
  arm-body separating planes in :mod:`.body_planes`);
* :mod:`.gauss`: the transcription scheme; :mod:`.variables`, :mod:`.transcription` and
  :mod:`.assembly`: the NLP's variables, graph and assembled derivatives;
  :mod:`.compiled`: optional C compilation of the interval functions;
* :mod:`.solve`: Ipopt (and fatrop) on the transcribed NLP.
"""

__all__: list[str] = []
