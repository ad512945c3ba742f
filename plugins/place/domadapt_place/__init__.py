"""domadapt-place: retrieval-based place recognition across sensing domains for domadapt.

The task ``place_recognition`` (a reference map captured in one domain, queries captured by another sensor on the
same route, each query located by its nearest reference images), its global descriptors (``densevlad``, ``bow``,
``netvlad``, ``feature``; entry-point group ``domadapt.descriptors``) and its datasets (``vpr_folder``,
``csv_poses``, ``kaist_multispectral``, ``synthetic_route``).
"""

__version__ = "0.1.0"
