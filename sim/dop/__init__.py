"""Motion-capture coverage, dilution of precision and camera placement (thesis chapter V, dop.md).

Modules, one job each (all positions in W: x North, y West, z Up, metres):

* ``config``        -- pydantic models and loaders of ``configs/cameras/*.yaml``
* ``cameras``       -- camera poses (aim point / yaw-pitch-roll / rotation) as arrays
* ``dop``           -- the vectorised DOP math: thesis pseudorange DOP, bearing covariance
* ``maps``          -- grids at a height, zone statistics, DOP along a path
* ``trajectory_io`` -- read a path from a recording CSV, a JSON or an NPZ
* ``exchange``      -- analytic two-Qball exchange path around a spherical obstacle
* ``placement``     -- greedy + coordinate-descent camera placement optimizer
* ``figures``       -- PNG figures (matplotlib, Agg)
* ``analysis``      -- the runs behind ``qball dop`` (writes PNG, NPZ, JSON, YAML)
"""
