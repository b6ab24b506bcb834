"""Location states from a trajectory, and RSS samples labelled with them.

- :mod:`h4lo.states.discretise`: the algorithms on arrays (the H4LO buffer algorithm, regular
  cells, filling a layout, adjacency, assigning points to states);
- :mod:`h4lo.states.labelling`: one state set over the walks of several sessions, and each
  session's RSS samples labelled with it (the shared body of the states plugins);
- :mod:`h4lo.states.files`: ``states.json`` and ``labels.csv``, written and read;
- one module per plugin: :mod:`h4lo.states.buffer`, :mod:`h4lo.states.grid`.
"""
