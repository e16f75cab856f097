"""wpt's own ray-casting acceleration structure: layout, build, traversal, per-pixel lists."""
