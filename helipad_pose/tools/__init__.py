"""Tools over the core: the command line, bag replay, demo, renderer and recordings."""
