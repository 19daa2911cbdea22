"""The bottom layer of granflow: errors, atomic files, the run directory and its lock.

Nothing here imports another part of granflow; every other layer may import it. The
layers, bottom to top (``tests/test_layers.py`` enforces them on the import graph):

1. ``granflow.core`` — errors, I/O, :class:`~granflow.core.rundir.RunDir`, the lock;
2. ``granflow.engines``, the dump and series readers (``granflow.postproc.dump``,
   ``granflow.postproc.series``), ``granflow.wall_meshes``;
3. ``granflow.decks`` — parameters, recipes, templates;
4. ``granflow.runner`` and ``granflow.run_checks``;
5. the analyses (the rest of ``granflow.postproc``);
6. ``granflow.experiments`` — the registry that ties each experiment's pieces together;
7. ``granflow.campaign`` and ``granflow.validation``;
8. the command line, ``granflow.cli``.
"""
