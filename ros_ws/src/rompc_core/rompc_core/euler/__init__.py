"""The nonlinear ALE Euler model of the fluid (paper eq. 1), as the plant evaluates it.

The residual, the numerical flux, the gas and the rigid motion of the mesh live in the
runtime core because the nonlinear plant (:mod:`rompc_core.nonlinear_plant`) evaluates
them every substep; the offline CFD (:mod:`offline.cfd`: mesh generation, steady
solves, trim, exact Jacobians, linearisation) builds on these very modules, so the
plant and the linear model are derived from one discretisation.
"""
