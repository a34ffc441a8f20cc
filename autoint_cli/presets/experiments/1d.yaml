# autoint experiment 1d: fit ∂Φ/∂x to the official demo polynomial on [−1, 2], then check Φ(b) − Φ(a)
# against the closed-form F(b) − F(a) over random intervals.
# Defaults sized for a 2-core CPU (use --threads 1 on a busy machine).
steps: 1500  # Adam steps fitting ∂Φ/∂x to f
batch: 256  # uniformly drawn training points per step
lr: 0.002  # Adam learning rate (cosine-decayed to 1 % over the run)
width: 64  # hidden width of Φ
layers: 4  # Linear layers of Φ
bands: 4  # normalised positional-encoding bands on x
activation: swish  # activation of Φ
lo: -1.0  # domain start
hi: 2.0  # domain end
intervals: 2000  # random test intervals [a, b] ⊂ [lo, hi]
seed: 0  # seeds the network and the data
