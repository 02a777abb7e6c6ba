"""The browser console (viser): tabs, forms and GUI, 3D scene, tuning, the robots panel, and the console process."""
