"""Benchmarks and fit checks (not installed with dofnerf; run from the repository root):

    python -m benchmarks.scatter [--quick]        # the scatter operator (make bench)
    python -m benchmarks.backbones                 # speed against error of the backbones
    python -m benchmarks.fitcheck --scene cards    # the grid backbone's fit check
"""
