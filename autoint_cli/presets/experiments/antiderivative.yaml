# autoint experiment antiderivative: supervise Φ itself with definite integrals F(x₂) − F(x₁) of F = sigmoid on
# [−4, 4] (supplement Eq. 16, Fig. 3); Φ should match F up to a constant, ∂Φ/∂x match F'.
# Defaults sized for a 2-core CPU (use --threads 1 on a busy machine).
steps: 2000  # Adam steps on random pairs (x₁, x₂)
batch: 256  # pairs per step
lr: 0.002  # Adam learning rate (cosine-decayed to 1 % over the run)
width: 64  # hidden width of Φ
layers: 4  # Linear layers of Φ
bands: 2  # normalised positional-encoding bands (on x mapped to [−1, 1])
activation: swish  # activation of Φ (the supplement uses Swish)
lo: -4.0  # domain start
hi: 4.0  # domain end
pairs: 2000  # held-out random pairs for the definite-integral error
seed: 0  # seeds the network and the data
