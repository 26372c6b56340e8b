"""Visualization and recording leaves; nothing in the pipeline imports this package.

- :mod:`cemsim.viz.plots`: matplotlib pictures (matplotlib imported lazily);
- :mod:`cemsim.viz.scene`: 3D mesh (trimesh, GLB) and animated mode shapes in an offline meshcat page;
- :mod:`cemsim.viz.recording`: MCAP recordings of time-domain runs for Foxglove (mcap);
- :mod:`cemsim.viz.report_page`: the reproduction report as one self-contained offline HTML page.

trimesh, meshcat and mcap (dependencies of cemsim) are imported only where they are used.
"""
