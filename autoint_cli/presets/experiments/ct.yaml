# autoint experiment ct: sparse-view CT (supplement §4.1, Fig. 2): Shepp–Logan sinogram, train on every
# k-th angle (true angles), inpaint the rest with Φ(t_max) − Φ(t_min); activation × subsampling.
# Defaults sized for a 2-core CPU (use --threads 1 on a busy machine).
size: 64  # phantom side in pixels = detector bins
angles: 64  # projection angles over [0°, 180°)
subsample: [4, 8, 16]  # keep every k-th angle
activations: [swish, sine, relu, softplus]  # the networks compared (Fig. 2)
supervision: integral  # chord integral of ∂Φ/∂t: samples/exact
samples: 16  # stratified samples per chord (grad supervision)
mirror: true  # also train on each ray's mirror (−ρ, θ + π): the same line
steps: 2000  # Adam steps per network
rays: 512  # training rays per step (capped at the number measured)
lr: 0.003  # Adam learning rate (cosine-decayed to 1 % over the run)
width: 64  # hidden width of Φ
layers: 4  # Linear layers of Φ
bands: 6  # positional-encoding bands on ρ (plain) and t (normalised)
theta_bands: 4  # normalised encoding bands on θ̂ (fewer: smoother across angles)
w0: 30.0  # frequency of the sine activation (SIREN)
seed: 0  # seeds the networks and the sampling
