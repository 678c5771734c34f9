"""The motion prior: the denoiser, the DDIM chain, the shipped `Prior` wrapper, the training data,
training and sampling."""
