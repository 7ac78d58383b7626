"""Pipeline stages, one module each: arrays and frozen parameter models in, arrays or results out.

Pre-processing (stages 1-6, run by :func:`treeskel.preprocess.run`): ``subsample``, ``ground``,
``ground_filter``, ``colour_noise``, ``outliers``, ``features``, ``cylinder``, ``branch_classifier``
(``grid`` holds the voxel hashing and compiled neighbourhood sums they share). Skeleton (stages 7-10):
``trunk``, ``branch_nodes``, ``graph``, ``leading``.
"""
