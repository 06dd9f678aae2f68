"""tracksynth.triangulate"""
