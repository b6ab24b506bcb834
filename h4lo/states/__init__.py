"""Location states from a trajectory, and RSS samples labelled with them.

- :mod:`h4lo.states.discretise`: a path cut into states on arrays (by a plugin's ``Cutting``),
  filling a layout, adjacency, assigning points to states;
- :mod:`h4lo.states.labelling`: one state set over the walks of several sessions, and each
  session's RSS samples labelled with it (the shared body of the states plugins);
- :mod:`h4lo.states.files`: ``states.json`` and ``labels.csv``, written and read;
- one module per plugin, with its algorithm: :mod:`h4lo.states.buffer` (the H4LO buffer
  algorithm), :mod:`h4lo.states.grid` (regular cells).
"""
