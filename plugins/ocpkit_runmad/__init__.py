"""The runMaD model of Nitschke et al. (2020): Hill muscles, point contact, arm torques."""
