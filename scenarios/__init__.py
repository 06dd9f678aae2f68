"""tracksynth.scenarios"""
