#!/usr/bin/env python3
"""Writes two small MAT v5 files with scipy, an independent writer for the matv5 reader tests.

Re-run from the repository root (scipy >= 1.7; the header text holds a creation date, so the
bytes change, the contents do not):

    python3 tests/data/metrics/make_mat.py

scipy_plain.mat is uncompressed, scipy_zlib.mat the same variables with zlib compression.
tests/metrics_matv5.rs knows these values:
  pose   3x15 double, pose[a, j] = 100 * j + a + 0.25 (column j is joint j)
  single 2x2  single  [[1.5, -2.0], [3.25, 1e-3]]
  small  1x4  int8    [-128, -1, 0, 127]
  big    1x2  uint64  [0, 2**53]
  flag   1x3  logical [True, False, True]
  cplx   1x2  complex [1 + 2j, -3.5 - 0.5j]
  empty  0x0  double
  label  char 'hello'            (skipped: char)
  s      struct {x: 1.0}         (skipped: struct)
  c      cell {1.0, 'a'}         (skipped: cell)
"""
import os

import numpy as np
import scipy.io

HERE = os.path.dirname(os.path.abspath(__file__))
pose = np.array([[100.0 * j + a + 0.25 for j in range(15)] for a in range(3)])
cell = np.empty((1, 2), dtype=object)
cell[0, 0] = 1.0
cell[0, 1] = "a"
data = {
    "pose": pose,
    "single": np.array([[1.5, -2.0], [3.25, 1e-3]], dtype=np.float32),
    "small": np.array([[-128, -1, 0, 127]], dtype=np.int8),
    "big": np.array([[0, 2**53]], dtype=np.uint64),
    "flag": np.array([[True, False, True]]),
    "cplx": np.array([[1 + 2j, -3.5 - 0.5j]]),
    "empty": np.zeros((0, 0)),
    "label": "hello",
    "s": {"x": 1.0},
    "c": cell,
}
for name, comp in (("scipy_plain.mat", False), ("scipy_zlib.mat", True)):
    scipy.io.savemat(os.path.join(HERE, name), data, do_compression=comp, oned_as="row")
    print(name, os.path.getsize(os.path.join(HERE, name)), "bytes")
