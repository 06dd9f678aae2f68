"""tracksynth.detect"""
