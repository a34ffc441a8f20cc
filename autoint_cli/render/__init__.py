"""Radiance fields rendered by automatic integration. Knows nothing of file formats.

Naming conventions (as in the paper's supplement §2–3):

- ``t``: distance parameter along a ray ``x = o + t·d``; ``posts`` [n_rays, N+1] are the section
  boundaries t_0 = near < t_1 < … < t_N = far; ``delta`` [n_rays, N] the section lengths.
- ``tau``: optical depth of a section, ∫σ dt over it; ``T``: transmittance before a section;
  ``w``: compositing weight of a section, T·(1 − e^(−τ)).
- grad mode: the grad networks σ̃(t) = ∂Φσ/∂t, c̃(t) = ∂Φc/∂t sampled inside sections (training);
  integral mode: Φσ, Φc evaluated at the posts only, sections from ΔΦ (rendering).
"""
