"""domadapt-example: an edge-consistency constraint, a labelled folder dataset and a recipe using both.

A third-party distribution of domadapt plugins, built on the public plugin surface only:

* ``edge_consistency`` (group ``domadapt.losses``): :class:`~domadapt_example.losses.EdgeConsistency`;
* ``folder_pair_csv`` (group ``domadapt.datasets``): :class:`~domadapt_example.data.FolderCSVDataset`;
* :mod:`domadapt_example.make_demo_data` writes a small two-domain folder pair to run the recipe on.

Modules are imported lazily by domadapt when a recipe names one of the plugins; importing this package imports
neither torch nor domadapt.
"""

__version__ = "0.1.0"
