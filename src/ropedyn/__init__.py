"""ropedyn: learn and control the dynamics of ropes from binary masks.

The method is locally linear latent dynamics (Zhang et al., ICRA 2021): a mask x is encoded to a
latent state g, an action u to a latent action a, and g(t+1) = K(t) g(t) + L(t) a(t).
"""

__version__ = "0.1.0"
