<?xml version="1.0" encoding="utf-8"?>
<!-- mideform default scene: grey diffuse mesh, a key light that follows the camera, and a
     background environment that mideform fills with a random image per view.
     Parameters given by mideform at load time: $mesh (PLY path), $res, $spp, $sppp.
     Required ids: "mesh" (the deformed shape) and "sensor"; optional ids that mideform drives:
     "light" (directional; its direction is sampled around the camera) and "background"
     (envmap; its image is the random background). -->
<scene version="3.0.0">
    <default name="res" value="224"/>
    <default name="spp" value="8"/>
    <default name="sppp" value="1"/>

    <integrator type="direct_projective">
        <integer name="sppc" value="$spp"/>
        <integer name="sppp" value="$sppp"/>
        <integer name="sppi" value="0"/>
    </integrator>

    <sensor type="perspective" id="sensor">
        <float name="fov" value="60"/>
        <float name="near_clip" value="0.01"/>
        <float name="far_clip" value="100"/>
        <transform name="to_world">
            <lookat origin="0, 0, 3" target="0, 0, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/>
            <integer name="height" value="$res"/>
            <string name="pixel_format" value="rgba"/>
            <rfilter type="box"/>
            <boolean name="sample_border" value="true"/>
        </film>
    </sensor>

    <emitter type="directional" id="light">
        <vector name="direction" value="0, 0, -1"/>
        <rgb name="irradiance" value="2.0"/>
    </emitter>

    <emitter type="envmap" id="background">
        <string name="filename" value="$background"/>
        <!-- never chosen for light sampling: the key light is then sampled every time (no
             noise from choosing between lights); the background still lights the mesh
             through BSDF-sampled rays -->
        <float name="sampling_weight" value="0"/>
    </emitter>

    <shape type="ply" id="mesh">
        <string name="filename" value="$mesh"/>
        <bsdf type="twosided"><bsdf type="diffuse">
            <rgb name="reflectance" value="0.5, 0.5, 0.5"/>
        </bsdf></bsdf>
    </shape>
</scene>
