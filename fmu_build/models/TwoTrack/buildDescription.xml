<?xml version="1.0" encoding="UTF-8"?>
<fmiBuildDescription fmiVersion="3.0">
  <BuildConfiguration modelIdentifier="TwoTrack" description="Shared library from plain C99 sources; compile with FMI3_FUNCTION_PREFIX defined empty and link libm">
    <SourceFileSet language="C99">
      <SourceFile name="fmi3Functions.c"/>
      <SourceFile name="cosimulation.c"/>
      <SourceFile name="model.c"/>
      <PreprocessorDefinition name="FMI3_FUNCTION_PREFIX" value=""/>
      <IncludeDirectory name="."/>
    </SourceFileSet>
    <Library name="m"/>
  </BuildConfiguration>
</fmiBuildDescription>
