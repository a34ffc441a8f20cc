# autoint experiment multivar: fit ∂²Φ/∂x∂y (∂³Φ/∂x∂y∂z) to 2-D/3-D targets, integrate over random boxes
# from 4 (8) corners of Φ (supplement Eq. 5, 7), compare with exact values and Monte Carlo.
# Defaults sized for a 2-core CPU (use --threads 1 on a busy machine).
targets: [gauss2d, image2d, gauss3d]
net:  # integral network Φ
  width: 64  # hidden width of Φ
  layers: 4  # Linear layers of Φ
  bands: 4  # normalised positional-encoding bands per coordinate
  activation: swish  # activation of Φ
train:  # fitting the grad network
  steps: 600  # Adam steps per 2-D target fitting ∂²Φ/∂x∂y to f
  steps_3d: 400  # Adam steps per 3-D target (∂³Φ/∂x∂y∂z costs about 2× per point)
  batch: 1024  # uniformly drawn training points per step
  lr: 0.003  # Adam learning rate (cosine-decayed to 1 % over the run)
gaussians: 5  # components of the Gaussian-mixture targets
image_size: 32  # side of the downsampled camera image (pixels)
boxes: 512  # random test boxes per target
mc_max_log2: 12  # MC is run with N = 2^0 … 2^mc_max_log2 samples per box
seed: 0  # seeds the targets, the networks and the data
