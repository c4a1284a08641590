"""Writes OUT: the scene file PLAIN (examples/sibenik.toml or a variant of it) with its
GeometryGroup root under a Transform (translate 0) under a Group, the same image through
a deeper graph. Used by transform_bench.sh and lockstep_bench.sh."""
import sys

plain, out = sys.argv[1], sys.argv[2]
s = open(plain).read()
old = '[nodes.root]\ntype = "geometry_group"\nchildren = ["sibenik"]\nquality = "sah"'
assert old in s, "examples/sibenik.toml's root changed"
s = s.replace(old, '[nodes.cathedral]\ntype = "geometry_group"\nchildren = ["sibenik"]\nquality = "sah"\n\n'
              '[nodes.moved]\ntype = "transform"\nchild = "cathedral"\ntranslate = [0.0, 0.0, 0.0]\n\n'
              '[nodes.root]\ntype = "group"\nchildren = ["moved"]')
open(out, "w").write(s)
