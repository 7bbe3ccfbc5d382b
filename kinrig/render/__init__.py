"""Offscreen rendering (``kinrig render``): scripts and clips to JPEG frames with MuJoCo's renderer."""
