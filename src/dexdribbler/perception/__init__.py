"""Ball perception for deployment (paper Sec. "Deployment Phase in Real World"): fisheye
camera geometry, the two measurement models and the Kalman filter that fuses them with the
estimator's ball velocity."""
