# @package data
# profile=smoke on a built-in scene: a small scene, so that a smoke run takes seconds.
width: 32
height: 24
num_views: 8
