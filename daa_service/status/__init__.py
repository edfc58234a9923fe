"""The status bus on Eclipse Zenoh: the only package besides link/ that imports a middleware (zenoh)."""
