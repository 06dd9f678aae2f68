"""tracksynth.render"""
